"""The period of a teacher trajectory (sim.base.period: the teacher file reader needs it too)."""
from sim.base.period import PeriodEstimate, estimate_period, window_correlation  # noqa: F401
