"""The paper's experiments as library code (``cortex experiment NAME`` runs them).

Each combines perception (:mod:`agents.perception`) with the simulator (:mod:`sim`): E1
physics-corrected perception, E2 self-calibration, E3 object permanence, G grasp detection.
:mod:`~agents.experiments.runner` runs any of them (trials with progress, JSONL, a summary,
a table, plots and the exit status).
"""

__all__: list[str] = []
