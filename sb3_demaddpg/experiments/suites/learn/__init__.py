"""A learning benchmark of any algorithms and settings over seeds (:mod:`.suite`)."""
