"""
Diagnostics: analyses of trained models and of long runs (the collapse study, the polar action chart, the critics'
and the formation's views, the action modes, the soak).
"""
