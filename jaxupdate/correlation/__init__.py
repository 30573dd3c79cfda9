"""The model against the test: the correlate workflow, the correlation table, FRFs and FRAC.

And the whitened residual b(p) of model and test (ModalProblem) that updating minimizes.
"""
