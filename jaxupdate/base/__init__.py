"""Base: what every wing uses and that knows no structure.

Errors, float64 configuration, argument checks, constants, array types, units, tables, number formatting, progress.
"""
