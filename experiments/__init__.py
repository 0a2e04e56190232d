"""Experiment definitions and their analysis, each run as `python -m experiments.NAME`."""

import envs

envs.use_plain_cpu_scheduler()  # before any experiment's first computation (envs.CPU_SCHEDULER_FLAG)
