"""The multi-replica consistency benchmark (``cortex bench consistency``).

Replicas as processes on hosts of their own (:mod:`.hosts`), a seeded workload
(:mod:`.workload`) through the native API or pydsr, a fault schedule (:mod:`.faults`), the
controller (:mod:`.run`), the checker of the recorded history (:mod:`.checker`) and what a
run shows (:mod:`.report`). :mod:`.bugs` holds the bugs planted to prove the checker.
"""

__all__: list[str] = []
