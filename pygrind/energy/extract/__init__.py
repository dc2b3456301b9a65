"""Contact dumps of a LIGGGHTS run -> collision events per rock particle -> energy.h5.

    python -m pygrind.energy.extract RUN_DIR

reads RUN_DIR/deck_columns.json ('energy' = the spec of :func:`pygrind.engine.dumps.contact_dump_lines`),
RUN_DIR/config.toml and RUN_DIR/post/initial.dump (id -> type, radius, mass), consumes the contact
dumps (FIFOs or files, one reader thread each) and writes RUN_DIR/energy.h5 through
:class:`pygrind.energy.store.EnergyWriter` (atomic).

A pair episode is one uninterrupted run of frames in which the pair (id_a < id_b) is listed; a wall
episode is one per (particle, mesh id), the row of largest overlap carrying its time series and the
other rows adding their dissipation power times the sample interval.  Energies per episode:
:mod:`pygrind.energy.reconstruct` (Eq. 3.4 normal damping work; tangential viscous and friction
work).  Frames are processed in vectorised batches; only open contacts are kept between batches.

Stages, a module each: `spec`, `tables`, `reading`, `kinematics`, `rebuild`, `rows`, `episodes`
(the contact tracker), `vec`, `balance` (the energy books) and `driver` (`extract_streams`,
`extract_run`, `main`); allocation (§3.3) and writing: :mod:`pygrind.energy.bookkeeping`.

End of stream before the expected last step (LIGGGHTS died or was killed): energy.h5 is closed with
complete = False keeping every complete frame's events. Contacts still open at the last frame are
closed there and flagged (`open_at_end` = True; their t_end_s is that frame's time).

Episodes, batches and the stages in detail: docs/energy.md (the extractor); its speed:
docs/performance.md."""
from __future__ import annotations

from ..bookkeeping import EVENT_BUFFER_ROWS, Episodes, EventBuffer, allocate
from .balance import BLOCK_TARGET_S, BalanceBook, contact_kind, mechanical_energy, rolling_power
from .driver import ExtractResult, extract_run, extract_streams, main
from .episodes import SLIP_DEAD_ZONE, VT_CHECK_TOL, ContactTracker
from .kinematics import (APPLIED_SLIP_BAND, Accelerations, DumpRows, Kinematics, dump_rows, frame_accelerations,
                         frame_kinematics, in_step_speed, relative_acceleration, set_exact_radii,
                         tangential_velocity_parts)
from .reading import (BATCH_FRAMES, CHUNK_FRAMES, MIN_READ_BYTES, PIPE_BYTES, READ_BYTES, TRIM_EVERY_CHUNKS,
                      DumpStreams, FrameAligner, _reader, chunk_bytes)
from .rebuild import complete_pair_frames, rebuild_pair_rows
from .rows import ContactRows, OpenContacts
from .spec import KIN_ROLE, DumpSpec
from .tables import ExtractError, LawTable, Particles

__all__ = ["APPLIED_SLIP_BAND", "Accelerations", "BATCH_FRAMES", "BLOCK_TARGET_S", "BalanceBook", "CHUNK_FRAMES", "ContactRows", "ContactTracker",
           "DumpRows", "DumpSpec", "DumpStreams", "EVENT_BUFFER_ROWS", "Episodes", "EventBuffer", "ExtractError",
           "ExtractResult", "FrameAligner", "KIN_ROLE", "Kinematics", "LawTable", "MIN_READ_BYTES", "OpenContacts",
           "PIPE_BYTES", "Particles", "READ_BYTES", "SLIP_DEAD_ZONE", "TRIM_EVERY_CHUNKS", "VT_CHECK_TOL",
           "allocate", "chunk_bytes", "complete_pair_frames", "contact_kind", "mechanical_energy", "rolling_power", "dump_rows", "extract_run", "extract_streams",
           "frame_accelerations", "frame_kinematics", "in_step_speed", "main", "rebuild_pair_rows",
           "relative_acceleration", "set_exact_radii", "tangential_velocity_parts"]
