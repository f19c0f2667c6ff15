"""
The suites: each a set of runs with its own output folder and run cap, and its report page.

- :mod:`.paper`: the paper's reproduction (docs/RESULTS.md);
- :mod:`.tasks`: the learners on the new tasks against the planner (docs/TASKS_RESULTS.md);
- :mod:`.mpe2`: every MPE2 scenario (docs/MPE2_RESULTS.md);
- :mod:`.learn`: a learning benchmark of any algorithms and settings.
"""
