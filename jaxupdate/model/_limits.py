"""What a model says of its parameters beyond its matrices: user bounds, prior standard deviations, the
factors of parts.

- **Bounds** (contract v1.2, `[bounds]` of a model file, `bounds` of a
  matrix model, `--bounds` on the command line): `(key, lo, hi)` rules, in the
  contract's units (relative changes; kg for point masses; N/m or N m/rad for
  springs and joints). A rule's key is a parameter name, a parameter kind
  (`EI`, `mass`, ...) or a shell pattern on the names (`slab*`); for one
  parameter, a rule naming it wins over its kind's, which wins over a
  pattern's. The command line's rules are laid over the file's
  (`Limits.overridden`).
- **Priors** (`[priors]`, `prior_std`, `--prior KEY=STD,...`): `(key, std)`
  rules with the same keys and precedence; the standard deviation of the
  relative change (subdomains, matrix parameters), of `log k` for springs and
  joints, in kg for point masses (contract v1.2). The fit is then the maximum a
  posteriori estimate (`_correction`). Without a rule a parameter takes its
  kind's **default prior** (`DEFAULT_PRIORS`, below); `--prior none` drops
  every rule and every default (the fit is then maximum likelihood).
- **Parts** (matrix models): the parameters whose `K_j`, `M_j` are a part
  of `K0`, `M0` (`K0 = R + sum K_j` with `R` and every `K_j` positive
  semidefinite, as an export of slabs and springs is): their factor `1 + p`
  must stay positive, like a frame subdomain's, and the fit keeps it so
  (`_matrix_model.matrix_parts`).

The physical domain (a factor `1 + p > 0`; springs, joints, point masses
`>= 0`) holds whatever the bounds say: the fit works inside both.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math

#: Default prior standard deviations by parameter kind, where neither the model
#: file nor the command line gives one: the kinds whose scale the model does not
#: fix and whose valleys the data leave flat. A matrix model's factors
#: (`other`: an exported slab or spring, whose physics the file does not state)
#: 0.5 in the relative change; springs 3.0 in `log k` around the structure's own
#: stiffness at the DOF (a factor 20 at one standard deviation; without it the
#: `log k` plateau of a spring the data barely see runs to 1e12); point masses
#: `MASS_PRIOR_FRACTION` of the structure's mass, centred on none.
#: None by default, each for a measured reason (`benchmarks/README.md`,
#: "Default priors"): member stiffness, sections and smeared mass (`EA`, `EI`,
#: `EIy`, `EIz`, `GJ`, `A`, `rhoA`), where every prior tried (0.3 to 1.0) changed
#: the stepwise path on the GARTEUR study and lost its goals, and a 0.3 prior on
#: `EA` led a 60 % bending loss with a mode swap to 12 picks with a beam's `EA`
#: at -0.975 instead of the loss alone; joints, whose reference is the rigid
#: connection's penalty stiffness, not knowledge (a prior around it pulled a
#: semi-rigid joint's fit towards rigid, and `B1.EI` was named in its place).
#: State one in `[priors]` or with `--prior EI=0.3,joint=2` where it is known.
DEFAULT_PRIORS = {"other": 0.5, "spring": 3.0}

#: The default prior of a point mass (kg, centred on no mass): this fraction of the structure's mass
#: (`structure_mass`), so that it does not depend on the mesh or the unit system.
MASS_PRIOR_FRACTION = 0.25


@dataclasses.dataclass(frozen=True)
class Limits:
    """Bound rules and the names of the factors of parts (module notes); hashable, immutable."""

    bounds: tuple[tuple[str, float, float], ...] = ()
    parts: frozenset[str] = frozenset()
    source: str | None = None
    priors: tuple[tuple[str, float], ...] = ()
    #: whether a parameter without a rule takes its kind's default (`DEFAULT_PRIORS`; off with `--prior none`)
    default_priors: bool = True

    def bound_of(self, name: str, kind: str) -> tuple[float, float] | None:
        """`(lo, hi)` of parameter `name` of kind `kind` (name over kind over pattern), or `None`."""
        hit = _rule_of(((k, (lo, hi)) for k, lo, hi in self.bounds), name, kind)
        return None if hit is None else hit

    def prior_of(self, name: str, kind: str, structure_mass: float | None = None) -> float | None:
        """The prior standard deviation of parameter `name`: a rule's (name over kind over pattern), else its
        kind's default (a point mass's from `structure_mass`, kg), or `None` (no prior)."""
        given = _rule_of(self.priors, name, kind)
        if given is not None or not self.default_priors:
            return given
        if kind == "mass":
            ok = structure_mass is not None and math.isfinite(structure_mass) and structure_mass > 0.0
            return MASS_PRIOR_FRACTION * structure_mass if ok else None
        return DEFAULT_PRIORS.get(kind)

    def prior_is_default(self, name: str, kind: str) -> bool:
        """Whether parameter `name`'s prior is its kind's default (no rule names it, its kind or a pattern)."""
        return self.default_priors and _rule_of(self.priors, name, kind) is None

    def with_priors(self, rules) -> "Limits":
        """These limits with the prior `rules` `(key, std)` laid over; `None` drops every prior and every
        default (`--prior none`)."""
        if rules is None:
            return dataclasses.replace(self, priors=(), default_priors=False)
        rules = tuple(rules)
        keys = {k for k, _ in rules}
        return dataclasses.replace(self, priors=tuple(r for r in self.priors if r[0] not in keys) + rules)

    def overridden(self, rules) -> "Limits":
        """These limits with the bound `rules` `(key, lo, hi)` laid over (they win for their keys)."""
        rules = tuple(rules)
        keys = {k for k, _, _ in rules}
        return dataclasses.replace(self, bounds=tuple(r for r in self.bounds if r[0] not in keys) + rules)

    def unmatched(self, names, kinds) -> list[str]:
        """The bound and prior keys that match none of the parameters `names` (of `kinds`)."""
        pairs = list(zip(names, kinds))
        keys = dict.fromkeys([k for k, _, _ in self.bounds] + [k for k, _ in self.priors])
        return [k for k in keys if not any(k in (n, kd) or fnmatch.fnmatchcase(n, k) for n, kd in pairs)]


def _rule_of(rules, name: str, kind: str):
    """The value of the rule for `name`: one naming it, else its kind's, else a matching pattern's (the last
    rule of a key wins: the command line's, laid over the file's); `None` when none applies."""
    rules = list(rules)
    for match in (lambda k: k == name, lambda k: k == kind, lambda k: fnmatch.fnmatchcase(name, k)):
        hits = [v for k, v in rules if match(k)]
        if hits:
            return hits[-1]
    return None


def check_prior(key: str, std: float, fail) -> tuple[str, float]:
    """One prior rule checked: a non-empty key and a positive finite standard deviation."""
    if not key:
        fail("a prior needs a parameter kind or name")
    if not (math.isfinite(std) and std > 0.0):
        fail(f"prior of {key!r}: expected a positive standard deviation, got {std:g}")
    return key, float(std)


def check_bound(key: str, lo: float, hi: float, fail) -> tuple[str, float, float]:
    """One bound rule checked: a non-empty key, `lo < hi`, no NaN (`fail(message)` raises)."""
    if not key:
        fail("a bound needs a parameter kind or name")
    if math.isnan(lo) or math.isnan(hi) or not lo < hi:
        fail(f"bound of {key!r}: expected LO < HI, got [{lo:g}, {hi:g}]")
    return key, float(lo), float(hi)
