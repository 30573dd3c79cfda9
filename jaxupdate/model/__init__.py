"""The finite element model: frame specs (2-D, 3-D), elements, assembly into affine K(p), M(p), dense and sparse.

Also DOF labels, rigid links, joint candidates, the loaded model and the updated-model builders.
"""
