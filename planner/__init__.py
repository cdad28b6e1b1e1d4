"""coafp.planner: mandrels and fiber paths, decomposition, time law, online correction, simulator, jobs.

Sub-modules are imported on demand: ``from planner import mandrels, paths, decompose, timing, online``.
"""
