"""DE-MADDPG's coordination on the UAV tasks: the suite (:mod:`.suite`) and its tables (:mod:`.report`)."""
