"""MATD3 beside MADDPG, and DE-MADDPG's twin global critics: the suite (:mod:`.suite`) and its tables (:mod:`.report`)."""
