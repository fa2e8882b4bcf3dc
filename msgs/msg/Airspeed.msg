# Air data for the simulated section: true airspeed and (optionally) density.
std_msgs/Header header
float64 true_airspeed_m_s
float64 air_density_kg_m3        # 0 or NaN: use the configured density
