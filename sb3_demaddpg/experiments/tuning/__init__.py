"""
Tuning: named candidates recorded as Optuna trials (:mod:`.candidates`), the study storages a sweep shares
(:mod:`.studies`, also the zoo's ``-optimize`` on ``--storage``).
"""
