"""kafsim orchestrator: the co-simulation master (slaves, system, algorithm, execution, observers,
manipulators, transforms), scenarios and session summaries, and recording (docs/architecture.md)."""
