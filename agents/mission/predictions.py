"""The simulation handler's part of a plan: each place predicted before the arm moves."""

from __future__ import annotations

import logging

import numpy as np

from agents.mission.plan import plan_actions, vec6
from agents.mission.planner import INTENTION
from dsr import Graph
from sim.handler import SimulationHandler
from sim.predict import Prediction, predict_place

__all__ = ["predict_pending"]

log = logging.getLogger("agents.mission.predictions")


def predict_pending(
    g: Graph, handler: SimulationHandler, horizon_s: float = 1.5, who: str = ""
) -> list[Prediction]:
    """Predict every ``release`` of the current plan that has no ``predicted_outcome`` yet
    (:func:`sim.predict.predict_place`) and write the outcome, the final pose and the time it
    took on its action node; the predictions made."""
    made = []
    for a in plan_actions(g, INTENTION):
        if a.kind != "release" or a.predicted is not None or a.place_pose is None:
            continue
        nid = g.id_of(a.obj)
        if nid is None:
            continue
        pred = predict_place(handler, nid, a.place_pose, horizon_s=horizon_s)
        g.update_node(
            a.id,
            {
                "predicted_outcome": pred.outcome,
                "predicted_pose": vec6(pred.pose),
                "predicted_ms": round(pred.seconds * 1000.0, 2),
            },
        )
        log.info(
            "%s: release of %s at %s predicted %s (ends %.0f mm away; %.1f ms)",
            who or "simulation",
            a.obj,
            np.round(a.place_pose[:3, 3], 1).tolist(),
            pred.outcome,
            pred.moved_mm,
            pred.seconds * 1000.0,
        )
        made.append(pred)
    return made
