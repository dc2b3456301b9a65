"""The extractor's reading of deck_columns.json's 'energy' entry (written by
:func:`pygrind.engine.dumps.contact_dump_lines`), typed once, with the defaults of run folders
written before a key existed."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...geometry import DRUM_AXIS
from .tables import ExtractError

#: the per-atom dump's role in the spec (pygrind.engine.dumps.ATOM_COLUMNS)
KIN_ROLE = "atoms"
PAIR_ROLE = "contacts_pair"
WALL_ROLE = "contacts_wall"
#: columns of a contact dump whose spec has no column map (pygrind.engine.dumps.N_DUMP_COLUMNS)
DEFAULT_N_COLUMNS = 12


@dataclass(frozen=True)
class DumpSpec:
    """What the extractor needs to know about the dumps of a run (SI)."""
    every: int                        # steps between frames
    dt_s: float                       # LIGGGHTS time step
    t_stabilization_s: float          # events starting before this are not 'stabilized'
    files: dict = field(default_factory=dict)        # role -> path relative to the run folder
    first_step: int = 0               # the rotate stage's first step (contacts present then began before)
    last_step: int | None = None      # the run's last step (None: completeness unknown)
    t_record_end_s: float | None = None
    mode: str | None = None           # energy.mode of the run
    n_columns: int = DEFAULT_N_COLUMNS
    pair_layout: str = "full"         # "full" (PAIR_COLUMNS) or "shear" (ids and shear history only)
    columns: dict = field(default_factory=dict)      # role -> column names
    gravity_m_s2: tuple | None = None  # None: dumps without the particles' accelerations
    rotation: bool = True             # False for decks integrated with fix nve (no rotation)
    wall_omega_rad_s: float = 0.0     # the walls' angular speed about wall_axis
    wall_axis: tuple = tuple(DRUM_AXIS)
    wall_velocity_m_s: tuple = (0.0, 0.0, 0.0)
    shell: dict | None = None         # the faceted shell {mesh, radius_m, n_facets}
    cylinder: dict | None = None      # the shell cylinder {mesh, radius_m, wall_omega_by_type_rad_s,
    #                                   history_columns} (pygrind.engine.dumps.contact_dump_lines)

    @classmethod
    def from_dict(cls, spec: dict) -> "DumpSpec":
        missing = [k for k in ("every", "dt_s", "t_stabilization_s") if k not in spec]
        if missing:
            raise ExtractError(f"deck_columns.json 'energy' lacks {', '.join(missing)} (not a pygrind-contacts spec?)")
        gravity = spec.get("gravity_m_s2")
        last = spec.get("last_step")
        t_end = spec.get("t_record_end_s")
        return cls(every=int(spec["every"]), dt_s=float(spec["dt_s"]),
                   t_stabilization_s=float(spec["t_stabilization_s"]), files=dict(spec.get("files", {})),
                   first_step=int(spec.get("first_step", 0)), last_step=None if last is None else int(last),
                   t_record_end_s=None if t_end is None else float(t_end), mode=spec.get("mode"),
                   n_columns=int(spec.get("n_columns", DEFAULT_N_COLUMNS)),
                   pair_layout=spec.get("pair_layout", "full"), columns=dict(spec.get("columns", {})),
                   gravity_m_s2=None if gravity is None else tuple(gravity),
                   rotation=bool(spec.get("rotation", True)),
                   wall_omega_rad_s=float(spec.get("wall_omega_rad_s", 0.0)),
                   wall_axis=tuple(spec.get("wall_axis", DRUM_AXIS)),
                   wall_velocity_m_s=tuple(spec.get("wall_velocity_m_s", (0.0, 0.0, 0.0))),
                   shell=spec.get("shell"), cylinder=spec.get("cylinder"))

    @property
    def short_pairs(self) -> bool:
        """The pair dump has the short layout (ids and shear history; forces rebuilt from the atoms)."""
        return self.pair_layout == "shear"

    @property
    def wall_omega_vector(self) -> np.ndarray:
        """The walls' angular velocity vector (rad/s)."""
        return float(self.wall_omega_rad_s) * np.asarray(self.wall_axis, float)

    @property
    def wall_velocity(self) -> np.ndarray:
        """The walls' translation velocity (m/s)."""
        return np.asarray(self.wall_velocity_m_s, float)

    def n_columns_of(self, role: str) -> int:
        """Columns of the dump of `role`: its column map's, else n_columns."""
        return len(self.columns[role]) if role in self.columns else self.n_columns

    def atom_column(self, name: str) -> int | None:
        """Index of column `name` in the atoms dump, None if it has none."""
        cols = list(self.columns.get(KIN_ROLE, []))
        return cols.index(name) if name in cols else None
