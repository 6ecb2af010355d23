"""ODE failures do not kill the process: they raise SimulationError, and a reset recovers fully."""
from __future__ import annotations

import numpy as np
import pytest

from sim.options import WorldOptions
from sim.world import SimulationError, World
from tests.sim.test_determinism import digest, scenario


def test_ode_assertion_is_caught_and_reset_recovers_bit_exactly() -> None:
    w = World()
    w.reset()
    # bypass push()'s validation: a NaN force makes ODE fail an internal assertion (by default
    # it would abort the whole process)
    w._s.push_force[0] = float("nan")
    w._s.push_steps = 1
    with pytest.raises(SimulationError, match=r"ODE error\): assertion"):
        w.step(5)
    with pytest.raises(SimulationError, match="broken"):
        w.step(1)
    assert digest(scenario(w)) == digest(scenario(World()))


def test_divergence_is_detected() -> None:
    w = World()
    w.reset()
    w.push([1e300, 0.0, 0.0], 0.1)
    with pytest.raises(SimulationError, match="diverged"):
        w.step(10)
    w.reset()
    w.step(50)
    assert not w.fallen


def test_quickstep_is_an_option_and_its_failure_is_reported() -> None:
    """dWorldQuickStep at 20 iterations cannot hold this model at 0.02 s (measured: it diverges
    within a second); the option exists and fails loudly rather than silently."""
    w = World(WorldOptions(solver="quickstep"))
    with pytest.raises(SimulationError):
        w.step(100)


@pytest.mark.parametrize("bad, msg", [
    (dict(dt=0.0), "WorldOptions.dt"), (dict(solver="euler"), "WorldOptions.solver"),
    (dict(max_contacts=9), "WorldOptions.max_contacts"), (dict(world_cfm=-1.0), "WorldOptions.world_cfm"),
])
def test_bad_options_name_the_field(bad: dict, msg: str) -> None:
    with pytest.raises(ValueError, match=msg):
        WorldOptions(**bad)


def test_bad_api_input_is_rejected_with_a_message() -> None:
    w = World()
    with pytest.raises(KeyError, match="unknown joint 'knee'"):
        w.set_targets({"knee": 0.1})
    with pytest.raises(ValueError, match="expected 22 values"):
        w.set_targets(np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        w.set_targets(np.full(22, np.nan))
    with pytest.raises(ValueError, match=r"shape \(3, 22\)"):
        w.step(3, targets=np.zeros((2, 22)))
    with pytest.raises(ValueError, match="heading_deg"):
        w.reset(heading_deg=float("inf"))
