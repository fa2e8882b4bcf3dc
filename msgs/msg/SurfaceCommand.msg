# Actuator set-point of one all-moving surface (topic /<surface>/command).
std_msgs/Header header
float64 deflection_rad           # actuator set-point θ_c of the all-moving surface
