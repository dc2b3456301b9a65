"""Orchestration: the dumps of a run -> batches -> trackers -> allocated events -> energy.h5
(`extract_streams`, `extract_run`) and the extractor process's command line (`main`)."""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...config import MillConfig, dump_toml, load_config
from ...engine.dumpfiles import DumpFormatError
from ...errors import UserError
from ...quantities import MillQuantities, mill_quantities
from ...runfolder import load_population
from ..bookkeeping import EventBuffer, allocate
from ..store import ALL_EVENT_COLUMNS as EVENT_COLUMNS, EnergyWriter
from .balance import BalanceBook, BalanceTotals
from .episodes import ContactTracker
from .kinematics import CylinderWall, dump_rows, frame_accelerations, frame_kinematics, set_exact_radii
from .reading import BATCH_FRAMES, TRIM_EVERY_CHUNKS, DumpStreams, _heap_trimmer, _peak_rss_mb, _rss_mb, tune_malloc
from .rebuild import add_cylinder_frames, complete_pair_frames
from .spec import KIN_ROLE, PAIR_ROLE, WALL_ROLE, DumpSpec
from .tables import ExtractError, LawTable, Particles


@dataclass
class ExtractResult:
    path: Path | None
    complete: bool
    n_frames: dict
    n_events: int
    truncated_frames: int
    last_step: int | None
    stats: dict = field(default_factory=dict)
    events: dict | None = None       # in-memory result (writer None)
    balance: BalanceTotals | None = None   # the energy books (pygrind.energy.extract.balance)


class Extraction:
    """The trackers of one extraction and what they feed: frames in, allocated events to the buffer."""

    def __init__(self, roles, spec: DumpSpec, cfg: MillConfig, parts: Particles, writer: EnergyWriter | None,
                 derived: MillQuantities):
        self.spec, self.cfg, self.parts, self.derived = spec, cfg, parts, derived
        self.laws = LawTable.build(derived, spec.dt_s, spec.every)
        # the per-atom kinematics dump (optional: run folders before it, synthetic tests) has no tracker
        self.kin_role = KIN_ROLE if KIN_ROLE in roles else None
        contact_roles = [r for r in roles if r != self.kin_role]
        self.book = BalanceBook(parts, derived.type_ball, spec.every, spec.dt_s, spec.gravity_m_s2)

        self.cylinder = CylinderWall.from_spec(spec.cylinder, spec.wall_axis)
        if self.cylinder is not None and not (self.kin_role and WALL_ROLE in roles):
            raise ExtractError("the shell cylinder's contacts are rebuilt from the atoms dump into the wall "
                               "dump's frames: the spec needs both")

        def tracker(role, select):
            return ContactTracker(role, parts, self.laws, spec.every, spec.dt_s, spec.first_step, derived.type_ball,
                                  derived.type_wall, spec.wall_omega_vector, spec.wall_velocity, spec.shell,
                                  select=select, book=self.book, cylinder=self.cylinder)
        # every contact in one tracker per dump: the rock contacts give the events, the ball-ball and
        # ball-wall ones the energy books only (select "both")
        self.trackers = {r: tracker(r, "both") for r in contact_roles}
        if spec.short_pairs and not self.kin_role:
            raise ExtractError("the pair dump has the short layout (ids and shear history), which needs the atoms "
                               "dump (spec files['atoms']) to rebuild its forces and overlaps")
        if spec.short_pairs and PAIR_ROLE in self.trackers:
            self.trackers[PAIR_ROLE].check_vt = False     # its F_t is rebuilt from the atoms' v_t
        self.buffer = EventBuffer(writer)
        self.is_ball_by_id = parts.type_by_id == derived.type_ball   # for the allocation (§3.3)
        self.frontier = {r: -np.inf for r in contact_roles}   # time of each dump's last frame fed
        self.pair_frames_without_atoms = 0   # short-layout pair frames dropped: no atoms frame at their step
        self._radius_column = spec.atom_column("radius") if self.kin_role else None
        self._history_columns = ([[spec.atom_column(c) for c in cols] for cols in spec.cylinder["history_columns"]]
                                 if self.cylinder is not None else [])
        if any(None in cols for cols in self._history_columns):
            raise ExtractError(f"the atoms dump lacks the cylinder's shear history columns "
                               f"{spec.cylinder['history_columns']}")
        self._exact_radii = False
        self._workspace = {}     # frame_kinematics' atom table, reused from batch to batch

    @property
    def n_frames(self) -> int:
        return sum(tr.n_frames for tr in self.trackers.values())

    def release(self, ready: dict) -> None:
        """Feed frames present in every dump to the trackers, one batch (BATCH_FRAMES frames, as the
        aligner cuts them) at a time."""
        batch_steps = BATCH_FRAMES * self.spec.every
        groups = sorted({f.step // batch_steps for fr in ready.values() for f in fr})
        for g in groups:
            self._release_batch({r: [f for f in fr if f.step // batch_steps == g] for r, fr in ready.items()})

    def _kinematics(self, atom_frames):
        """The atoms' kinematics of a batch (None without the atoms dump); the exact radii once."""
        if not self.kin_role:
            return None
        if atom_frames and not self._exact_radii and self._radius_column is not None:
            set_exact_radii(self.parts, atom_frames[0].data[:, 0], atom_frames[0].data[:, self._radius_column])
            self._exact_radii = True
        return frame_kinematics(atom_frames, self.parts, self._history_columns or None, self._workspace)

    def _release_batch(self, batch: dict) -> None:
        """Feed one batch of frames to the trackers, with the particles' accelerations."""
        if not any(batch.values()):
            return
        atom_frames = batch.pop(self.kin_role) if self.kin_role else None
        kin = self._kinematics(atom_frames)
        self.book.add_kinematics(kin)
        if self.spec.short_pairs and PAIR_ROLE in batch:
            batch[PAIR_ROLE], n_dropped = complete_pair_frames(batch[PAIR_ROLE], kin, self.parts, self.laws)
            self.pair_frames_without_atoms += n_dropped
        if self.cylinder is not None:
            batch[WALL_ROLE] = add_cylinder_frames(batch[WALL_ROLE], atom_frames, kin, self._history_columns,
                                                   self.parts, self.laws, self.cylinder, self.derived.type_wall,
                                                   self.spec.wall_omega_vector)
        gravity = self.spec.gravity_m_s2
        # dumps written before the wall compute covered every particle (no gravity in the spec) lack the
        # ball-wall forces: their in-step normal force stays the binary estimate
        types = self.parts.type_by_id
        decoded = {r: dump_rows(frames, r, types, self.laws.n, self.derived.type_wall) for r, frames in batch.items()}
        acc = None if gravity is None else frame_accelerations(batch, self.parts, self.laws, gravity,
                                                               self.derived.type_wall, self.spec.rotation, decoded)
        for r, frames in batch.items():
            self._add(self.trackers[r].feed(frames, acc, kin, decoded[r]))
            if frames:
                self.frontier[r] = frames[-1].step * self.spec.dt_s
        safe = min(min(self.frontier.values()), min(tr.min_open_start() for tr in self.trackers.values()))
        self.buffer.flush(safe)

    def _add(self, episodes) -> None:
        if episodes is not None:
            shares = self.cfg.energy
            self.buffer.add(allocate(episodes, self.is_ball_by_id, self.parts.mass_by_id, shares.ball_share_rock,
                                     shares.wall_share_rock, self.spec.t_stabilization_s))

    def finish(self) -> None:
        """End of the streams: close the open contacts, write everything, merge the late events."""
        for tr in self.trackers.values():
            self._add(tr.close())
        self.buffer.flush(np.inf, force=True)
        self.buffer.merge_late()

    def stats(self, reports: dict, errors: list, rss_trace: list, cpu: dict) -> dict:
        trackers = self.trackers.values()
        n_checked = sum(tr.n_vt_checked for tr in trackers)
        return {**cpu, "rows": {r: tr.n_rows for r, tr in self.trackers.items()},
                "unanchored_slip_contacts": sum(tr.n_unanchored for tr in trackers),
                "normal_fit_fallbacks": sum(tr.n_fallback for tr in trackers),
                "vt_check_rows": n_checked,
                "vt_check_agree_fraction": sum(tr.n_vt_agree for tr in trackers) / max(1, n_checked),
                "vt_check_agree_by_role": {r: tr.n_vt_agree / tr.n_vt_checked for r, tr in self.trackers.items()
                                           if tr.n_vt_checked},   # (no pair rows with the short layout)
                "pair_frames_without_atoms": self.pair_frames_without_atoms,
                "secondary_wall_rows": self.trackers[WALL_ROLE].n_secondary if WALL_ROLE in self.trackers else 0,
                "late_events_merged": self.buffer.n_late, "errors": errors, "rss_trace_mb": rss_trace,
                "peak_rss_mb": _peak_rss_mb(), "open_contacts_max": max(tr.max_open for tr in trackers),
                "messages": [m for rep in reports.values() for m in rep.messages]}

    def kept_events(self) -> dict:
        """The events in memory (writer None), in write order."""
        kept = self.buffer.kept
        return ({c: np.concatenate([p[c] for p in kept]) for c in kept[0]} if kept else
                {c: np.zeros(0, dt_) for c, dt_ in EVENT_COLUMNS.items()})


def _stream(extraction: Extraction, streams: DumpStreams) -> tuple[float, list]:
    """Read the dumps to their end, feeding every ready batch; returns (CPU in the trackers (s), the
    resident memory (MB) at 1, 2, 4, ... pieces: it must not grow with the run)."""
    track_s, rss_trace, n_chunks = 0.0, [], 0
    trim = _heap_trimmer()
    streams.start()
    try:
        for ready in streams.ready_batches():
            c1 = time.process_time()
            extraction.release(ready)
            track_s += time.process_time() - c1
            n_chunks += 1
            if n_chunks & (n_chunks - 1) == 0:       # at 1, 2, 4, 8, ... chunks (before a trim)
                rss_trace.append((extraction.n_frames, _rss_mb()))
            if trim is not None and n_chunks % TRIM_EVERY_CHUNKS == 0:
                trim(0)
    finally:
        streams.stop()
    extraction.release(streams.rest())
    return track_s, rss_trace


def extract_streams(paths: dict[str, Path], spec: dict | DumpSpec, cfg: MillConfig, parts: Particles,
                    writer: EnergyWriter | None, derived: MillQuantities,
                    progress: bool = False) -> ExtractResult:
    """Consume the contact dumps (files or FIFOs, one thread each) and write events; derived: the
    run's quantities (mill_quantities of its condition and population: the contact laws)."""
    spec = spec if isinstance(spec, DumpSpec) else DumpSpec.from_dict(spec)
    t0 = time.process_time()
    extraction = Extraction(list(paths), spec, cfg, parts, writer, derived)
    streams = DumpStreams(paths, spec)
    track_s, rss_trace = _stream(extraction, streams)
    reports = streams.close()
    extraction.finish()
    last_steps = [rep.last_step for rep in reports.values() if rep.last_step is not None]
    last_step = min(last_steps) if last_steps else None
    truncated = sum(rep.truncated_frames for rep in reports.values()) + extraction.pair_frames_without_atoms
    # the last frame is the last multiple of `every` up to the run's last step
    complete = (not streams.errors and spec.last_step is not None and last_step is not None
                and last_step > spec.last_step - spec.every and truncated == 0)
    cpu = {"cpu_parse_s": streams.parse_s, "cpu_track_s": track_s, "cpu_total_s": time.process_time() - t0}
    stats = extraction.stats(reports, streams.errors, rss_trace, cpu)
    buf = extraction.buffer
    n_events = buf.n + sum(len(p["particle_id"]) for p in buf.kept) if writer is None else writer.n_events
    balance = extraction.book.totals()
    if writer is not None and balance is not None:
        writer.write_balance(balance)
    return ExtractResult(None, complete, {r: tr.n_frames for r, tr in extraction.trackers.items()}, n_events,
                         truncated, last_step, stats, extraction.kept_events() if writer is None else None,
                         balance)


def _read_run_spec(run_dir: Path) -> tuple[DumpSpec, MillConfig, dict]:
    """(the 'energy' spec of deck_columns.json, the run's config, role -> dump path), checked."""
    columns = run_dir / "deck_columns.json"
    if not columns.exists():
        raise ExtractError(f"{columns} does not exist: not a pygrind run folder (deck not written)")
    raw = json.loads(columns.read_text()).get("energy") or {}
    if not raw:
        raise ExtractError(f"{columns} has no 'energy' spec: the run was made with energy.mode = 'off'")
    cfg_path = run_dir / "config.toml"
    if not cfg_path.exists():
        raise ExtractError(f"{cfg_path} does not exist (the runner writes the resolved config there)")
    spec = DumpSpec.from_dict(raw)
    if not spec.files:
        raise ExtractError(f"{columns}: the 'energy' spec lists no dump files")
    paths = {r: run_dir / p for r, p in spec.files.items()}
    for r, p in paths.items():
        if not p.exists():
            raise ExtractError(f"contact dump {p} ({r}) does not exist")
    return spec, load_config(cfg_path), paths


def extract_run(run_dir: str | Path, progress: bool = False) -> ExtractResult:
    """The runner's entry point: RUN_DIR -> RUN_DIR/energy.h5 (see the package docstring)."""
    run_dir = Path(run_dir)
    spec, cfg, paths = _read_run_spec(run_dir)
    derived = mill_quantities(cfg, population=load_population(run_dir))   # a regenerated charge (pygrind.grind) has its own
    parts = _wait_initial(run_dir / "post" / "initial.dump", paths)
    attrs = {"engine": "liggghts", "mode": spec.mode or cfg.energy.mode, "config_toml": dump_toml(cfg),
             "t_stabilization_s": spec.t_stabilization_s, "t_record_start_s": spec.t_stabilization_s,
             "dt_s": spec.dt_s, "sample_every_steps": spec.every,
             "notes": ("events from LIGGGHTS contact dumps, reconstructed with the linear spring-dashpot law "
                       "(pygrind.energy.reconstruct); open_at_end marks contacts closed at the last frame")}
    writer = EnergyWriter(run_dir / "energy.h5", parts.table(cfg.rock.top_size_mm * 1e-3, derived.type_ball), attrs)
    try:
        res = extract_streams(paths, spec, cfg, parts, writer, derived, progress)
    except BaseException:
        writer.close(complete=False, t_record_end_s=spec.t_record_end_s or 0.0, n_frames=0, truncated_frames=0)
        raise
    t_end = (res.last_step or 0) * spec.dt_s
    stats = res.stats
    res.path = writer.close(complete=res.complete,
                            t_record_end_s=t_end if not res.complete else float(spec.t_record_end_s),
                            n_frames=int(max(res.n_frames.values(), default=0)),
                            truncated_frames=int(res.truncated_frames),
                            unanchored_slip_contacts=int(stats["unanchored_slip_contacts"]),
                            extract_peak_rss_mb=float(stats["peak_rss_mb"]), extract_cpu_s=float(stats["cpu_total_s"]),
                            extract_stats=json.dumps(dict(stats), default=str))
    return res


def _wait_initial(init: Path, paths: dict, timeout_s: float = 3600.0) -> Particles:
    """initial.dump is written by the settle deck before the rotate deck opens the FIFOs."""
    t0 = time.time()
    while not init.exists():
        if time.time() - t0 > timeout_s:
            raise ExtractError(f"{init} did not appear within {timeout_s} s")
        time.sleep(0.2)
    return Particles.from_dump(init)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pygrind.energy.extract",
                                 description="LIGGGHTS contact dumps of RUN_DIR -> RUN_DIR/energy.h5")
    ap.add_argument("run_dir")
    args = ap.parse_args(argv)
    tune_malloc()          # this process only extracts: keep freed arrays mapped (reading.tune_malloc)
    try:
        res = extract_run(args.run_dir)
    except (UserError, DumpFormatError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{res.path}: {res.n_events} events, frames {res.n_frames}, complete={res.complete}, "
          f"truncated_frames={res.truncated_frames}, cpu {res.stats['cpu_total_s']:.2f} s")
    return 0
