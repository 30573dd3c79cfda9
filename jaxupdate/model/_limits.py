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
  posteriori estimate (`_correction`). `--prior none` drops every rule.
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


@dataclasses.dataclass(frozen=True)
class Limits:
    """Bound rules and the names of the factors of parts (module notes); hashable, immutable."""

    bounds: tuple[tuple[str, float, float], ...] = ()
    parts: frozenset[str] = frozenset()
    source: str | None = None
    priors: tuple[tuple[str, float], ...] = ()

    def bound_of(self, name: str, kind: str) -> tuple[float, float] | None:
        """`(lo, hi)` of parameter `name` of kind `kind` (name over kind over pattern), or `None`."""
        hit = _rule_of(((k, (lo, hi)) for k, lo, hi in self.bounds), name, kind)
        return None if hit is None else hit

    def prior_of(self, name: str, kind: str) -> float | None:
        """The prior standard deviation of parameter `name` (name over kind over pattern), or `None`."""
        return _rule_of(self.priors, name, kind)

    def with_priors(self, rules) -> "Limits":
        """These limits with the prior `rules` `(key, std)` laid over; `None` drops every prior (`--prior none`)."""
        if rules is None:
            return dataclasses.replace(self, priors=())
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
