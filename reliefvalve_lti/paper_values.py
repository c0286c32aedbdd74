"""Numbers printed in the paper, for comparison only (never used as model inputs).

Each constant names its source.  Rounding is half a unit of the last printed digit.
"""

TABLE4 = {"p_s": 23.0e6, "p_c": 20.5e6, "x": 0.10e-3, "y": 0.45e-3}
"""Table 4, steady operating point at 90 L/min [Pa, Pa, m, m]."""

TABLE4_ROUNDING = {"p_s": 0.05e6, "p_c": 0.05e6, "x": 0.005e-3, "y": 0.005e-3}
"""Half a unit of the last digit printed in Table 4 [Pa, Pa, m, m]."""

TABLE4_FLOW = 90e-3 / 60
"""Flow of Table 4, 90 L/min [m^3/s]."""

RESPONSE_TIMES = {"contrast": 9.9e-3, "d_r2=1.6mm": 12.5e-3, "d_r2=0.8mm": 31.6e-3}
"""Section 5.4 (Figs. 17, 18, 21): time for p_s to reach the set value after the 0 -> 90 L/min step [s]."""

FLUCTUATION_AMPLITUDES = {"original": 0.39e6, "contrast": 1.64e6}
"""Section 5.3, experiment: pressure fluctuation amplitude near the rated point [Pa]."""

FLUCTUATION_RELATIVE = {"original": 0.016, "contrast": 0.066}
"""Section 5.3: the same amplitudes relative to the rated pressure [-]."""

CONDITION_I_PRINTED = 0.5
"""Condition I as printed: omega_c / omega_1 >= 0.5 (Sec. 4.3.1)."""

CONDITION_II_PRINTED = "omega_c/omega_1 <= 2 sqrt(K_h1/K_m1)"
"""Condition II as printed (Sec. 4.3.1); it overlaps Condition I."""
