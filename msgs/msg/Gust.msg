# A measured or externally generated vertical gust, for every simulated
# surface (air data, like the airspeed): it holds from the step after it
# arrives until the next one, on top of the node's own turbulence.
std_msgs/Header header
float64 vertical_velocity_m_s    # positive down (the sense of plunge h): an updraft is negative
