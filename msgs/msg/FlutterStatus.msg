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
float64 growth_rate_per_s        # σ of the amplitude envelope, 1/s: negative while decaying; NaN if unknown
float64 damping_ratio            # estimated from the data: ζ = −σ/√(σ² + ω²) over the last cycles (up to 8); NaN if unknown
float64 linear_flutter_airspeed_m_s   # model-based, current density and command
float64 flutter_margin                # 1 − airspeed / linear flutter airspeed
float64 measured_flutter_airspeed_m_s  # data-based: where the damping ratio of the decays measured at each airspeed flown,
                                      # fitted by a straight line against airspeed, reaches zero; NaN until two airspeeds
                                      # at least 2 m/s apart show damping falling with airspeed
float64 measured_flutter_margin       # 1 − airspeed / measured_flutter_airspeed_m_s; NaN while that is unknown
