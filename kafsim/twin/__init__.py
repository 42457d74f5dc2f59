"""A twin of *this* robot (issue 25): identify the plant from recorded sessions
(:mod:`kafsim.twin.identify`) and tune the controller's gains for a population
(:mod:`kafsim.twin.tune`). docs/identification.md says how and how well.

Layer: above ``kafsim.sessions`` / ``kafsim.orchestrator`` / ``kafsim.fmus``, below the CLI.
"""
