"""Prefect flows: the pipeline, one stage, the GRPO sweep and the multi-seed reproduction.

A flow run without ``PREFECT_API_URL`` starts Prefect's temporary (ephemeral) server and waits at most
``PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS`` for it (Prefect's default: 20 s). On a 2-core machine busy with
training that start took longer (`python -m flows.sweep` failed with "Timed out while attempting to connect to
ephemeral Prefect API server" at a load average of ~4), so the flows allow 120 s unless the variable is set. The
server's telemetry is off unless set (no network at run time; the Makefile exports the same).
"""

import os

os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
