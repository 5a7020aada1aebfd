"""Baseline controllers: PD laws (thesis eqs 4.9-4.14), allocators (4.2), planners (4.3)."""
