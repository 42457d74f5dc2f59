"""kafsim orchestrator: co-simulation master, quantisation stage, recording and the CLI."""
