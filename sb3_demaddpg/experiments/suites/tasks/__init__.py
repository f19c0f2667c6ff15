"""
The learners on the new tasks: the suite (:mod:`.suite`), the report page (:mod:`.report`) and the references' table
(:mod:`.table`).
"""
