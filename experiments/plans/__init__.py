"""The experiments that run many commands, as plans for the orchestrator (experiments/orchestrator.py): the
simulator benchmark (Tables I and II), the real-data benchmark (Table I on NanoBench flights) and the ablation
study. Each is ``python -m experiments.plans.<name>`` with its flags (``--help``) and a ``--dry-run``."""
