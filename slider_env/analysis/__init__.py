"""Analysis of recorded runs (plain numpy/scipy; no simulation, no plotting).

Inputs are plain arrays as stored by ``slider_env.records.HalfCycleRecords``: per half-cycle
``jump`` (s_g), ``xg``, ``theta`` and ``springs`` [n, N-1].

* ``distributions``: jump histogram, moments (the central second moment is fig. 11's).
* ``periods``: quiescent / creep half-cycles and periods, their durations with censoring.
* ``fits``: maximum-likelihood fits with CIs: geometric (creep), power law with exponential
  cut-off (quiescent), even/odd ratio, binned goodness of fit.
* ``profiles``: slider positions, spring-length branches and slopes, key sliders, Delta l_m,
  ageing trends and the first-jump correlation.
* ``scan``: <v_g>, the jump variance, the rest fraction and eq. 11 over several runs.
"""

from .distributions import (Histogram, JumpMoments, central_second_moment, jump_histogram,
                            jump_moments, raw_second_moment)
from .fits import (EvenOddRatio, GeometricFit, GoodnessOfFit, TruncatedPowerLawFit,
                   binned_goodness_of_fit, even_odd_ratio, fit_geometric,
                   TailSelection, fit_truncated_power_law, ks_distance, local_even_odd_ratio,
                   select_t_min, truncated_power_law_log_z, truncated_power_law_logpmf,
                   truncated_power_law_sf)
from .periods import Durations, Periods, classify, durations, pool_durations, split_periods
from .profiles import (AgeProfile, AgeingTrend, age_profile, BranchSlopes, Correlation, KeySliders, ageing_trend,
                       branch_slopes, correlation, delta_lm, dilation_mask, first_jump_correlation,
                       first_jump_pairs, key_sliders, predicted_slopes, slider_displacements,
                       slider_positions, split_key, spring_slopes)
from .scan import ScanTable, batch_means_se, run_statistics, scan_table

__all__ = [
    # distributions
    "Histogram", "JumpMoments", "jump_histogram", "jump_moments", "raw_second_moment",
    "central_second_moment",
    # periods
    "Durations", "Periods", "classify", "split_periods", "durations", "pool_durations",
    # fits
    "GeometricFit", "TruncatedPowerLawFit", "EvenOddRatio", "GoodnessOfFit", "fit_geometric",
    "fit_truncated_power_law", "truncated_power_law_log_z", "truncated_power_law_logpmf",
    "truncated_power_law_sf", "even_odd_ratio", "local_even_odd_ratio", "binned_goodness_of_fit",
    "TailSelection", "ks_distance", "select_t_min",
    # profiles
    "BranchSlopes", "KeySliders", "AgeingTrend", "AgeProfile", "age_profile", "Correlation", "slider_positions",
    "slider_displacements", "dilation_mask", "spring_slopes", "predicted_slopes", "branch_slopes",
    "split_key", "key_sliders", "delta_lm", "ageing_trend", "correlation", "first_jump_pairs",
    "first_jump_correlation",
    # scan
    "ScanTable", "batch_means_se", "run_statistics", "scan_table",
]
