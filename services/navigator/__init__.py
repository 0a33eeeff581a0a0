"""Navigator: the executive of thesis fig. 4-34 (localise, plan, turn, drive, pause, re-plan)."""
