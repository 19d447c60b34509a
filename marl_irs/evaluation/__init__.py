"""Evaluation: the paper's methods, statistics, figures and reports (eval/paper.py,
eval/scaling.py)."""
