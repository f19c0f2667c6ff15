"""
Every MPE2 scenario: the suite (:mod:`.suite`), its report (:mod:`.report`) and the analyses of its runs
(:mod:`.head_to_head`, :mod:`.messages`, :mod:`.treasure`).
"""
