"""energy.h5 readers: schema version, and one-line errors for damaged or foreign files (tiny
hand-made files; no engine)."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from pygrind.breakage.histories import histories_from_energy, load_histories
from pygrind.energy.store import (SCHEMA_VERSION, EnergyDataError, load_energy, read_energy_header,
                                  write_energy)
from pygrind.errors import EnergyFileError, UserError


def _write(tmp_path, attrs=None):
    n = 4
    parts = {"id": [1, 2], "type": [2, 1], "kind": [0, 1], "size_class": [0, -1],
             "diameter_m": [6e-3, 25e-3], "mass_kg": [4e-4, 6e-2]}
    ev = {"particle_id": np.ones(n, int), "partner_id": np.full(n, 2), "partner_kind": np.ones(n, int),
          "t_start_s": np.linspace(1.1, 1.9, n), "t_end_s": np.linspace(1.1, 1.9, n) + 1e-3,
          "e_normal_J": np.full(n, 1e-4), "e_tangential_J": np.zeros(n), "share": np.full(n, 0.9),
          "energy_J": np.full(n, 9e-5), "energy_J_per_kg": np.full(n, 0.225), "v_impact_m_s": np.ones(n),
          "delta_max_m": np.full(n, 1e-5), "stabilized": np.ones(n, bool)}
    p = tmp_path / "energy.h5"
    write_energy(p, parts, ev, {"t_record_start_s": 1.0, "t_record_end_s": 2.0} if attrs is None else attrs)
    return p


def _one_line(e) -> str:
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def test_writer_stamps_the_schema_version_and_the_loader_reads_it(tmp_path):
    p = _write(tmp_path)
    with h5py.File(p, "r") as f:
        assert f.attrs["schema_version"] == SCHEMA_VERSION == 1
    d = load_energy(tmp_path)
    assert len(d.events) == 4 and list(d.particles["id"]) == [1, 2]
    assert not d.events["open_at_end"].any()        # optional column written with its default
    h = read_energy_header(p)
    assert (h["n_events"], h["n_particles"], h["schema_version"]) == (4, 2, 1)


def test_a_file_without_schema_version_is_todays_layout(tmp_path):
    p = _write(tmp_path)
    with h5py.File(p, "a") as f:
        del f.attrs["schema_version"]
        del f["events"]["open_at_end"]                # older files lack the optional column too
    d = load_energy(p)
    assert len(d.events) == 4 and not d.events["open_at_end"].any()
    assert load_histories(tmp_path).n_events == 4


@pytest.mark.parametrize("version", [2, 0, "1"])
def test_unknown_schema_version_is_refused_naming_file_and_versions(tmp_path, version):
    p = _write(tmp_path)
    with h5py.File(p, "a") as f:
        f.attrs["schema_version"] = version
    with pytest.raises(EnergyFileError) as e:
        load_energy(p)
    msg = _one_line(e)
    assert str(p) in msg and f"schema_version {version!r}" in msg and "version(s) 1" in msg
    with pytest.raises(UserError, match="is not supported"):      # the analysis path says the same
        load_histories(tmp_path)
    with pytest.raises(EnergyFileError, match="is not supported"):
        read_energy_header(p)


def test_truncated_or_foreign_file_is_one_line(tmp_path):
    p = _write(tmp_path)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 3])
    with pytest.raises(EnergyFileError) as e:
        load_energy(p)
    assert str(p) in _one_line(e)
    p.write_bytes(b"not an hdf5 file at all")
    with pytest.raises(EnergyFileError, match="cannot be read as HDF5") as e:
        load_energy(p)
    assert str(p) in _one_line(e)
    p.write_bytes(b"")
    with pytest.raises(EnergyFileError, match="cannot be read as HDF5"):
        load_histories(tmp_path)


def test_missing_file_is_energy_data_error(tmp_path):
    with pytest.raises(EnergyDataError, match="energy.h5 does not exist"):
        load_energy(tmp_path)


def _damage(p, fn):
    with h5py.File(p, "a") as f:
        fn(f)


@pytest.mark.parametrize("damage, needle", [
    (lambda f: f["events"].__delitem__("t_end_s"), "dataset /events/t_end_s is missing"),
    (lambda f: f.__delitem__("particles"), "group /particles is missing"),
    (lambda f: (f["particles"].__delitem__("mass_kg"), f["particles"].create_dataset("mass_kg", data=[1.0])),
     "/particles/mass_kg has 1 rows, /particles/id 2"),
    (lambda f: (f["events"].__delitem__("energy_J"), f["events"].create_dataset("energy_J", data=[b"x"] * 4)),
     "/events/energy_J has dtype "),
    (lambda f: (f["particles"].__delitem__("id"), f["particles"].create_dataset("id", data=[1.5, 2.5])),
     "/particles/id has dtype float64; expected int64"),
    (lambda f: (f["events"].__delitem__("share"), f["events"].create_dataset("share", data=np.ones((4, 2)))),
     "/events/share is not a 1-D dataset"),
])
def test_malformed_tables_name_file_and_fault(tmp_path, damage, needle):
    p = _write(tmp_path)
    _damage(p, damage)
    with pytest.raises(EnergyFileError) as e:
        load_energy(p)
    msg = _one_line(e)
    assert str(p) in msg and needle in msg


def test_missing_attribute_is_named(tmp_path):
    p = _write(tmp_path, attrs={"t_record_end_s": 2.0})
    d = load_energy(p)
    with pytest.raises(EnergyFileError) as e:
        histories_from_energy(d)
    assert _one_line(e) == f"{p}: attribute 't_record_start_s' is missing"
    with pytest.raises(EnergyFileError, match="t_record_start_s"):
        d.record_duration_s
