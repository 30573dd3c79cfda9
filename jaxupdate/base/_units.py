"""Systems of units of a model file (`units`, contract v1.1): plausibility bounds and unit names.

The engine itself is unit-free: $K \\phi = \\omega^2 M \\phi$ gives $\\omega$ in
rad/s in any consistent set whose time unit is the second, so a model in N, mm,
tonne or in kip, ft, kip s^2/ft has the same frequencies in Hz as the same
structure in SI. Units matter at two places only, and both live here:

- the plausibility checks of the readers, which catch unit slips (E in MPa in
  an SI file): their bounds are SI magnitudes scaled to the declared system,
  and off for `"consistent"`, where no magnitude is implausible;
- the names of the units in which identified masses and springs are reported.
"""

from __future__ import annotations

import dataclasses

from ._errors import InputError

#: Accepted values of a model file's `units` key.
UNIT_SYSTEMS = ("SI", "N-mm-t", "consistent")
#: Smallest plausible Young's modulus, Pa (soft rubber is ~1e6 Pa).
E_MIN_PA = 1.0e6
#: Largest plausible Young's modulus, Pa (diamond is ~1.2e12 Pa).
E_MAX_PA = 1.0e13
#: Largest plausible density, kg/m^3 (osmium is 2.26e4; smeared non-structural mass stays far below).
RHO_MAX_KG_M3 = 1.0e9
#: Largest accepted |coordinate|, m: beyond it a length is a unit slip or garbage.
MAX_COORDINATE_M = 1.0e9

_ROTATIONS = ("rx", "ry", "rz")


@dataclasses.dataclass(frozen=True)
class UnitSystem:
    """A system of units: its names and the SI value of one of its units of stress, density and length.

    `stress_si`, `density_si`, `length_si` are `None` for `"consistent"`: the
    set is not known, so magnitudes are not checked.
    """

    name: str
    force: str
    length: str
    mass: str
    stress: str
    density: str
    stress_si: float | None
    density_si: float | None
    length_si: float | None

    @property
    def checks_magnitudes(self) -> bool:
        return self.stress_si is not None

    def e_bounds(self) -> tuple[float, float] | None:
        """Plausible range of E in this system, or `None` when magnitudes are not checked."""
        if self.stress_si is None:
            return None
        return E_MIN_PA / self.stress_si, E_MAX_PA / self.stress_si

    def rho_max(self) -> float | None:
        return None if self.density_si is None else RHO_MAX_KG_M3 / self.density_si

    def max_coordinate(self) -> float | None:
        return None if self.length_si is None else MAX_COORDINATE_M / self.length_si

    def stiffness_unit(self, dof: str) -> str:
        """The unit of a spring on `dof` (a translation or a rotation)."""
        if dof in _ROTATIONS:
            return f"{self.force} {self.length}/rad"
        return f"{self.force}/{self.length}"


SI = UnitSystem("SI", "N", "m", "kg", "Pa", "kg/m^3", 1.0, 1.0, 1.0)
N_MM_T = UnitSystem("N-mm-t", "N", "mm", "t", "MPa", "t/mm^3", 1.0e6, 1.0e12, 1.0e-3)
CONSISTENT = UnitSystem(
    "consistent", "force", "length", "mass", "stress", "mass/length^3", None, None, None
)
_SYSTEMS = {s.name: s for s in (SI, N_MM_T, CONSISTENT)}

#: How to declare a system, for refusals of an undeclared non-SI model.
DECLARE_HINT = (
    "a model in N, mm, tonne declares units = \"N-mm-t\" (E in MPa, rho in t/mm^3); one in another "
    "consistent set (kip-ft-s, kip-in-s, ...) declares units = \"consistent\""
)


def unit_system(name, source: str | None = None, field: str = "units") -> UnitSystem:
    """The `UnitSystem` called `name` (`"SI"`, `"N-mm-t"` or `"consistent"`); `InputError` otherwise."""
    if not isinstance(name, str) or name not in _SYSTEMS:
        raise InputError(
            f"expected one of {', '.join(repr(s) for s in UNIT_SYSTEMS)}, got {name!r}", source=source, field=field
        )
    return _SYSTEMS[name]


def check_modulus(value: float, system: UnitSystem, source: str | None, field: str, symbol: str = "E") -> None:
    """Refuse a Young's (or shear, `symbol="G"`) modulus outside the plausible range of `system`, saying why."""
    bounds = system.e_bounds()
    if bounds is None:
        return
    lo, hi = bounds
    if value < lo:
        if system is SI:
            hint = f"given in MPa or GPa? SI units are Pa; {DECLARE_HINT}"
        else:
            hint = f"given in GPa? {system.name} units are {system.stress}"
        raise InputError(
            f"{symbol} = {value:g} {system.stress} is implausibly small (below {lo:g} {system.stress}; {hint})",
            source=source,
            field=field,
        )
    if value > hi:
        hint = "given in Pa? N-mm-t units are MPa" if system is N_MM_T else f"{system.name} units are {system.stress}"
        raise InputError(
            f"{symbol} = {value:g} {system.stress} is implausibly large (above {hi:g} {system.stress}; {hint})",
            source=source,
            field=field,
        )


def check_density(value: float, system: UnitSystem, source: str | None, field: str) -> None:
    """Refuse a density far above any material's in `system` (kg/m^3 in an N-mm-t file)."""
    top = system.rho_max()
    if top is not None and value > top:
        hint = "given in kg/m^3? N-mm-t units are t/mm^3 (steel 7.85e-9)" if system is N_MM_T else f"{system.name} units are {system.density}"
        raise InputError(
            f"rho = {value:g} {system.density} is implausibly large (above {top:g} {system.density}; {hint})",
            source=source,
            field=field,
        )


def check_coordinate(value: float, system: UnitSystem, source: str | None, field: str) -> None:
    """Refuse a coordinate beyond `MAX_COORDINATE_M` (scaled to `system`; not checked for `"consistent"`)."""
    top = system.max_coordinate()
    if top is not None and abs(value) > top:
        raise InputError(
            f"coordinate {value:g} {system.length} is implausibly large (more than {top:g} {system.length}; "
            f"{system.name} units are {system.length})",
            source=source,
            field=field,
        )


def unit_of(name: str, system: UnitSystem | str = SI) -> str:
    """The unit in which the value of parameter `name` is reported, in `system`.

    Subdomain parameters are relative changes (unitless) in every system;
    `mass.<node>` is a mass, `spring.<node>.<dof>` and
    `joint.<element>.<end>.<dof>` are stiffnesses of a translation or a
    rotation, in the model's units.
    """
    if isinstance(system, str):
        system = unit_system(system)
    parts = name.split(".")
    if parts[0] == "mass":
        unit = system.mass
    elif parts[0] in ("spring", "joint"):
        unit = system.stiffness_unit(parts[-1])
    else:
        return "relative change"
    # A consistent set is not named in the file: say whose units these are.
    return unit if system.checks_magnitudes else f"{unit} (model units)"


def units_of_model(model) -> UnitSystem:
    """The unit system of a loaded model (its spec's `units`; SI for a matrix model or a spec without one)."""
    return unit_system(getattr(getattr(model, "spec", None), "units", "SI") or "SI")
