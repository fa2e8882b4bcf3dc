# An input as it took effect: the step at whose start the real-time loop
# applied it. Recorded (topic /freeplay/input_events), not published: replay
# feeds these values at these steps through the same Fleet::step.
uint8 AIR_DATA=0
uint8 COMMAND=1
uint8 RESET=2                    # /<surface>/reset: back to the initial condition
uint8 SETTING=3                  # a parameter set: parameter and value
uint8 GUST=4                     # the gust topic: value = the vertical gust applied, m/s, positive down
std_msgs/Header header           # stamp = the step's stamp; frame_id = the surface (COMMAND) or "" (AIR_DATA)
uint64 step
uint8 kind
float64 true_airspeed_m_s        # AIR_DATA: the value applied; 0 otherwise
float64 air_density_kg_m3        # AIR_DATA: the value applied; 0 otherwise
float64 deflection_rad           # COMMAND: the value applied; 0 otherwise
string parameter                 # SETTING: the name, relative to the surface in frame_id ("" = the node's); "" otherwise
float64 value                    # SETTING: the value set (integers and bools as float64); GUST: the gust, m/s; 0 otherwise
