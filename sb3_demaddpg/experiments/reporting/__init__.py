"""
Reporting: statistics over seeds (:mod:`.stats`), figures (:mod:`.figures`) and the gap to the planner
(:mod:`.optimality`).
"""
