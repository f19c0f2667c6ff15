"""Dispatch: many runs over a local process pool (:mod:`.pool`) or as Ray tasks on a cluster (:mod:`.ray_tasks`)."""
