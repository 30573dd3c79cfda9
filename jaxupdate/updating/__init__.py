"""Updating: localization (stepwise, best subspace, fuzzy, intervals), correction, uncertainty, batching.

And the update workflow: localize, correct, correlate before and after.
"""
