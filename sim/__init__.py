"""The simulation: PyBullet kept in sync with the graph, and the simulated hardware.

It implements :mod:`hw`'s interfaces in simulation (:mod:`~sim.arm`: the simulated Gen3;
:mod:`~sim.wrist_camera`: the synthetic RGB-D camera), renders the truth world
(:mod:`~sim.truth`, :mod:`~sim.camera`, :mod:`~sim.tags`, :mod:`~sim.sensor_noise`,
:mod:`~sim.layouts`) and mirrors the graph into physics (:mod:`~sim.handler`).
PyBullet is imported by :mod:`sim.bullet` alone. It may import :mod:`dsr` and :mod:`hw`,
never :mod:`agents`.
"""

__all__: list[str] = []
