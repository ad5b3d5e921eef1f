"""The agents of the CORTEX reference system, their runtime and the ``cortex`` command line.

The top floor: it may import :mod:`dsr`, :mod:`hw` and :mod:`sim`.

- the runtime (:mod:`~agents.runtime`, :mod:`~agents.config`, :mod:`~agents.params`,
  :mod:`~agents.cpu_latency`): lifecycle, layered configuration, typed parameters;
- the agents (arm controller, scene estimator, simulation handler, hand detector, mission
  manager, and the small built-in ones), each a thin wrapper of a library;
- :mod:`agents.perception`: tag detection, the estimator's logic, hand landmarks (no sim);
- :mod:`agents.experiments`: the paper's experiments, combining perception and the simulator;
- the command line (:mod:`~agents.cli`) and the demos.
"""

__all__: list[str] = []
