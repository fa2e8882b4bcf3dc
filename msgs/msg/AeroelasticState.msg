# State of one simulated surface at the start of step `step` (stamp = that time).
std_msgs/Header header
uint64 step
float64 sim_time_s
float64 true_airspeed_m_s
float64 air_density_kg_m3
float64 reduced_velocity
float64 commanded_deflection_rad
float64 pitch_rad
float64 pitch_rate_rad_s
float64 plunge_m
float64 plunge_rate_m_s
float64 induced_flow_m_s         # λ₀
float64 gust_velocity_m_s        # vertical gust flown over this step, positive down (the sense of plunge): turbulence + the gust topic
