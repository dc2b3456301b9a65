"""The state of a grind (GRIND_DIR/state.json), typed: what a resumed grind continues from.

The JSON layout is the one :data:`FORMAT` names; :meth:`GrindState.from_json` refuses another
format, a missing or unknown key, with one line naming the file.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import GrindStateError
from ..fileio import atomic_write_json, read_json
from .population import Population

STATE_FILE = "state.json"
FORMAT = "pygrind-grind-2"      # 2: BII progeny and fines kept in the mill by default
STATUSES = ("running", "complete")


@dataclass
class TopCurve:
    """Unbroken top-size mass (kg) against grinding time (s): the start, then one point per break."""
    t_s: list[float]
    top_kg: list[float]

    def extended(self, t_s, top_kg) -> "TopCurve":
        return TopCurve(self.t_s + [float(t) for t in t_s], self.top_kg + [float(m) for m in top_kg])


@dataclass(eq=False)
class GrindState:
    """Everything a grind has done so far.

    settings and config_toml are the grind's GrindSettings (as JSON) and condition (TOML, no
    comments): a resume must give the same.  cycles holds each cycle's record (as cycle.json),
    basic the rates of the first cycle's basic energy data, psd the size distribution in the
    mill at the start and after every cycle; last_record_s is the latest segment's recording
    window (s), None before the first.
    """
    settings: dict[str, Any]
    config_toml: str
    top0_kg: float
    n_eff_top: float
    population: Population
    curve: TopCurve
    psd: list[dict]
    status: str = "running"
    cycles_done: int = 0
    t_grind_s: float = 0.0
    cycles: list[dict] = field(default_factory=list)
    basic: dict | None = None
    last_record_s: float | None = None
    format: str = FORMAT

    def replace(self, **changes) -> "GrindState":
        return dataclasses.replace(self, **changes)

    @property
    def complete(self) -> bool:
        return self.status == "complete"

    def to_json(self) -> dict[str, Any]:
        """The state.json document (population and curve as plain lists)."""
        d = {"format": self.format, "settings": self.settings, "config_toml": self.config_toml,
             "status": self.status, "cycles_done": self.cycles_done, "t_grind_s": self.t_grind_s,
             "top0_kg": self.top0_kg, "n_eff_top": self.n_eff_top, "population": self.population.to_dict(),
             "curve": {"t_s": self.curve.t_s, "top_kg": self.curve.top_kg}, "cycles": self.cycles,
             "basic": self.basic, "psd": self.psd}
        if self.last_record_s is not None:
            d["last_record_s"] = self.last_record_s
        return d

    @classmethod
    def from_json(cls, d: Any, source: str = "state.json") -> "GrindState":
        """The state of a state.json document; GrindStateError naming source if it is of another
        format or a key is missing, unknown or of the wrong kind."""
        if not isinstance(d, dict):
            raise GrindStateError(f"{source}: not a pygrind grind state (a JSON object expected)")
        if d.get("format") != FORMAT:
            raise GrindStateError(f"{source}: not a pygrind grind state of format {FORMAT!r} "
                                  f"(format {d.get('format')!r})")
        names = {f.name for f in dataclasses.fields(cls)}
        required = {f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING
                    and f.default_factory is dataclasses.MISSING}
        if set(d) - names or required - set(d):
            raise GrindStateError(f"{source}: grind state with unknown keys {sorted(set(d) - names)} "
                                  f"or missing keys {sorted(required - set(d))}")
        if d.get("status", "running") not in STATUSES:
            raise GrindStateError(f"{source}: status = {d['status']!r}; allowed {', '.join(STATUSES)}")
        try:
            return cls(**{**d, "population": Population.from_dict(d["population"]),
                          "curve": TopCurve(list(d["curve"]["t_s"]), list(d["curve"]["top_kg"])),
                          "top0_kg": float(d["top0_kg"]), "n_eff_top": float(d["n_eff_top"]),
                          "cycles_done": int(d.get("cycles_done", 0)), "t_grind_s": float(d.get("t_grind_s", 0.0))})
        except (TypeError, KeyError, ValueError) as e:
            raise GrindStateError(f"{source}: malformed grind state ({type(e).__name__}: {e})") from None

    def save(self, grind_dir: str | Path) -> Path:
        """Write GRIND_DIR/state.json atomically."""
        return atomic_write_json(Path(grind_dir) / STATE_FILE, self.to_json(), indent=1)


def load_state(grind_dir: str | Path) -> GrindState | None:
    """The state of a grind folder, None if it has none; GrindStateError if it is unreadable."""
    p = Path(grind_dir) / STATE_FILE
    if not p.exists() and not p.is_symlink():
        return None
    return GrindState.from_json(read_json(p, "grind state", error=GrindStateError), str(p))
