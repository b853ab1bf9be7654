"""The only place where time advances.

* :mod:`~bench.sim.harness`: prepares a batch of runs (one controller; per run a
  case, a disturbance, a plant) and turns the raw loop output into
  :class:`~bench.sim.harness.RunResult` objects (status, trace, statistics);
* :mod:`~bench.sim.engine`: the two stepping loops of one semantics, numpy
  (any controller) and numba-compiled (controllers with an elementwise kernel),
  the compiled one generated from :mod:`~bench.sim.loop_template`; beside it
  :mod:`~bench.sim.batch` (the batch a loop takes and the output it fills) and
  :mod:`~bench.sim.compiled` (the compiled loop rendered, cached and compiled);
* :mod:`~bench.sim.actuators`, :mod:`~bench.sim.noise`: the kernels that apply
  actuator limits and measurement noise between controller and plant;
* :mod:`~bench.sim.navigation`: the navigation layer (dead reckoning, fixes, one
  filter) between plant and law (issue 21);
* :mod:`~bench.sim.currents`, :mod:`~bench.sim.waves`: the water the plant meets
  (currents smooth in time and varying in space, wave orbital velocity), sampled
  before the loop; :mod:`~bench.sim.ocean_perf`: the compiled loop's speed with
  them on.
"""
