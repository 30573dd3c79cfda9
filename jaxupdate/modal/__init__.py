"""Modes of a model and their derivatives: modal analysis, Nelson's method, tracked modes, the sensitivity matrix.

Also what compares two mode sets (MAC and the other measures, pairing), which the tracking needs.
"""
