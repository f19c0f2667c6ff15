"""The sweep of both algorithms' shared defaults on UAVCluster-v0: the suite (:mod:`.suite`) and its table (:mod:`.report`)."""
