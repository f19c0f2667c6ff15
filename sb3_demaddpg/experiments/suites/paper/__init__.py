"""
The paper's reproduction: the grid of Table 2 and its variants (:mod:`.suite`), its command (:mod:`.cli`), figures
(:mod:`.report`, :mod:`.fig7`) and page (:mod:`.page`).
"""
