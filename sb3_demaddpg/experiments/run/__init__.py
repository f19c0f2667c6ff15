"""
Running: one resumable run (:mod:`.runner`) of a :class:`~.spec.RunSpec` on an env target (:mod:`.targets`: the UAV
cluster, a PettingZoo id), with the algorithms it knows by name (:mod:`.algorithms`), their settings from rl-zoo
configs (:mod:`.configs`), its files (:mod:`.files`) and the readers of finished runs (:mod:`.readers`).
"""
