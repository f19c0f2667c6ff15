"""
Tuning: named candidates recorded as Optuna trials (:mod:`.candidates`), the study storages a sweep shares
(:mod:`.studies`), and the sweep through the zoo's own Optuna tuning (:mod:`.zoo_sweep`).
"""
