"""The engine's thresholds, one named constant each, with the reason for its value.

A threshold written as a literal in several signatures drifts (one copy is
changed, another is not) and hides its reason; each one lives here and the
modules import it.
"""

from __future__ import annotations

#: Smallest MAC for a test mode to pair with a model mode. 0.5 is the common
#: engineering floor (Allemang 2003): two shapes at MAC 0.5 share half their
#: energy, below it a "pair" is as likely a different mode as the same one.
MAC_THRESHOLD = 0.5

#: Model modes computed beyond the number of test modes, as the pairing
#: window: a test mode may pair with a model mode a few places away (a missed
#: test mode, a swap of close modes, modes that reorder during a correction),
#: and 6 covers the swaps seen in the reference paper's frame with margin.
EXTRA_MODES = 6

#: A sensitivity column whose norm is below this times the largest has no
#: effect on the data: it is round-off of a zero column (the influence of a
#: parameter on DOFs no sensor and no used mode sees), 1e-12 being about 10^4
#: times the double-precision unit round-off of the exact derivatives.
DEAD_COLUMN_RTOL = 1e-12

#: The same for the fuzzy method's alpha-cut systems, whose columns are
#: interval midpoints: their round-off is that of an interval solve, about
#: 100 times larger.
FUZZY_DEAD_COLUMN_RTOL = 1e-10

#: In forward selection, a candidate whose column, projected off the columns
#: already selected, keeps less than this fraction of its norm is (to round-off
#: of the Gram-Schmidt steps, about sqrt(eps)) in their span: selecting it
#: would make the least-squares system singular.
SPAN_RTOL = 1e-8

#: Two candidates whose sensitivity columns have `|cos| >=` this are
#: collinear: a 0.5 % difference in direction is below what a 1 % / 10 %
#: measurement uncertainty can resolve.
COLLINEAR_COS = 0.995

#: A singular value of the whitened Jacobian below this times the largest is
#: a direction the data do not see (its standard deviation is `1 / s`, so
#: such a direction is at least 10^8 times less certain than the best one;
#: the exact Jacobian is accurate to about 1e-10 relative, so a true null
#: direction lands well below it and a physical one well above).
RANK_RTOL = 1e-8

#: A whitened Jacobian whose condition number exceeds this is reported as
#: ill-conditioned: its weakest direction is known 10^6 times worse than its
#: best, which the standard deviations then show but a reader should be told.
ILL_CONDITIONED = 1e6

#: Components of a null-space direction below this (relative to its largest)
#: are left out of its printed combination, and a parameter whose null-space
#: components are all below it keeps a finite standard deviation (it is an
#: estimable function: Searle, *Linear Models*, 1971, ch. 5).
NULL_COMPONENT_RTOL = 1e-6

#: An identified mode whose modal phase collinearity is below this is far
#: from a real normal mode (two close modes merged into one pole, or a
#: complex mode): `identify` says so, and `update` keeps it out of its fit by
#: default. A real normal mode identified from noisy FRFs keeps MPC near 1
#: (0.996 and above on the tests' towers); on a square tower whose modes at
#: 24.4 and 25.0 Hz (2 % apart, 2 % damping) were merged into one at 24.6 Hz,
#: MPC was 0.59 and the fit on it named a floor mass of 1.2 t instead of the
#: damaged brace.
MPC_HOLD_OUT = 0.9
