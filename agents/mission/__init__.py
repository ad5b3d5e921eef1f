"""The deliberative loop: missions, plans, and their execution (see :mod:`.planner`)."""

__all__: list[str] = []
