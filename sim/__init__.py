"""The plant side: the plant-model API (:class:`PlantModel`) and the linear full car
(:class:`Plant`).

The node that puts a model on a bus is :class:`sim.node.PlantNode`; roads are
:func:`sim.roads.make_road`, metrics :func:`sim.metrics.trace_metrics`.
"""

from sim.api import PlantModel
from sim.plant import Plant, PlantTrace

__all__ = ["Plant", "PlantModel", "PlantTrace"]
