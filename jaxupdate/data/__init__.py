"""The measured data: test modes and FRFs as types, and identification of modes from FRFs.

Stabilization, pole-residue fit, the identified modes' uncertainty; numpy only, no file format.
"""
