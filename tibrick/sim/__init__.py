"""The simulator: systems of bodies and force terms, their state, and the integrator.

* :mod:`~tibrick.sim.system`: :class:`System` (bodies + terms + pulses), the RBSM
  terms, and the one scene -> system path;
* :mod:`~tibrick.sim.terms`: force terms (block-sparse, diagonal damping);
* :mod:`~tibrick.sim.classes`, :mod:`~tibrick.sim.plan`: body classes, and what an
  integrator compiles for a system (decided on the host);
* :mod:`~tibrick.sim.state`, :mod:`~tibrick.sim.integrator`: the device state and
  velocity Verlet;
* :mod:`~tibrick.sim.excite`, :mod:`~tibrick.sim.sampling`: pulses and initial
  states; strips and probes gathered on the device;
* :mod:`~tibrick.sim.run`: a scene in, a run directory out.
"""
from .. import runtime as _runtime

_runtime.taichi()          # first import of Taichi: its banner goes to standard error, not stdout

# each @ti.kernel and @ti.func in a class body reads its frame's line (Taichi's
# _inside_class): through linecache here, as for Taichi's own (30 ms of import)
with _runtime.fast_frame_lines():
    from . import sampling, spectrum, watchdog  # noqa: E402, F401
    from .integrator import Integrator  # noqa: E402
    from .system import System, from_scene, rbsm_system  # noqa: E402


def rbsm_simulation(model, dt: float, damping=None, pulses=(), **kw) -> Integrator:
    """An :class:`Integrator` of the RBSM of ``model`` (:func:`rbsm_system`);
    ``kw`` go to the integrator (precision, dt_crit, layout, block, serial, fast, ...)."""
    return Integrator(rbsm_system(model, damping, pulses), dt, **kw)


__all__ = ["Integrator", "System", "from_scene", "rbsm_simulation", "rbsm_system"]
