# The online LCO/flutter detector's verdict for one surface.
uint8 STABLE=0
uint8 LCO=1
uint8 IRREGULAR=2                # bounded, not periodic: quasi-periodic or chaotic
uint8 DIVERGENT=3
std_msgs/Header header
uint64 step
uint8 state
bool flag                        # true for LCO, IRREGULAR, DIVERGENT
float64 amplitude_rad
float64 frequency_hz             # NaN before a cycle was seen
uint32 period                    # 1, 2, … for a period-n LCO; 0 if none
float64 growth_rate_per_s        # negative while decaying; NaN if unknown
float64 damping_ratio            # NaN if unknown
float64 linear_flutter_airspeed_m_s   # model-based, current density and command
float64 flutter_margin                # 1 − airspeed / linear flutter airspeed
