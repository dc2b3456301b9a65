"""The shared validation mechanism, the atomic writer and the SIGTERM handler."""
from __future__ import annotations

import json
import os
import signal
import threading

import numpy as np
import pytest

from pygrind import errors
from pygrind.fileio import atomic_write_bytes, atomic_write_json, atomic_write_text, safe_open_for_write
from pygrind.signals import Terminated, install_sigterm_as_interrupt, interrupts_deferred, sigterm_as_interrupt
from pygrind.validation import Bound, check, check_array, choice, integer, interval, require, unit_of


# ----------------------------------------------------------------------------- validation
def _msg(value, bound, where="rock.top_size_mm"):
    with pytest.raises(errors.ValidationError) as e:
        check(where, value, bound)
    assert "\n" not in str(e.value)
    return str(e.value)


def test_message_names_field_value_and_range():
    assert _msg(-1, interval("(0.1, inf) mm")) == "rock.top_size_mm = -1 is out of range; allowed (0.1, inf) mm"
    assert _msg(1.0, interval("[0, 1)")) == "rock.top_size_mm = 1.0 is out of range; allowed [0, 1)"
    assert _msg(0, interval("(0, 1]")).endswith("allowed (0, 1]")
    assert _msg(3, integer(0, 2)) == "rock.top_size_mm = 3 is out of range; allowed an integer in [0, 2]"
    assert _msg("x", choice("a", "b")) == "rock.top_size_mm = 'x' is not allowed; allowed: 'a', 'b'"


@pytest.mark.parametrize("value, why", [
    (float("nan"), "is not finite"), (float("inf"), "is not finite"), (-float("inf"), "is not finite"),
    (True, "is not a number"), (np.bool_(False), "is not a number"), ("0.5", "is not a number"),
    (None, "is not a number"), ([0.5], "is not a number"),
])
def test_numbers_refuse_nan_inf_bools_and_strings(value, why):
    assert why in _msg(value, interval("(-inf, inf)"))


@pytest.mark.parametrize("value, why", [
    (2.5, "is not an integer"), (2.0, "is not an integer"), (1e300, "is not an integer"),
    (10 ** 300, "is too large"), (2 ** 63, "is too large"), (True, "is not a number"), ("3", "is not a number"),
])
def test_integers_refuse_fractions_floats_and_huge_values(value, why):
    msg = _msg(value, integer(0))
    assert why in msg and "allowed an integer in [0, inf)" in msg
    assert len(msg) < 120                               # a huge value is shown short


def test_allowed_values_come_back_as_python_numbers():
    assert check("n", np.int64(3), integer(1, 4)) == 3 and type(check("n", np.int64(3), integer(1, 4))) is int
    assert type(check("x", np.float64(0.5), interval("[0, 1]"))) is float
    assert check("x", 0, interval("[0, 1]")) == 0 and check("x", 1, interval("[0, 1]")) == 1
    assert check("x", 2 ** 63 - 1, integer(0, 2 ** 63, hi_open=True)) == 2 ** 63 - 1
    assert check("m", "b", choice("a", "b")) == "b"
    for v, b in [(1, choice(True, False)), (True, choice(1, 2)), (1.0, choice(1, 2))]:   # own kind only
        with pytest.raises(errors.ValidationError):
            check("c", v, b)


def test_error_class_is_the_callers():
    with pytest.raises(errors.ConfigError):
        check("a", -1.0, interval("[0, 1]"), errors.ConfigError)
    for cls in (errors.ConfigError, errors.BreakageParameterError, errors.AustinError, errors.SpecError):
        assert issubclass(cls, errors.UserError) and issubclass(cls, ValueError)


def test_intervals_parse_and_print_exactly():
    b = interval("(0, 0.2] s")
    assert (b.lo, b.hi, b.lo_open, b.hi_open, b.unit) == (0, 0.2, True, False, "s")
    assert interval("[-5, 10]").describe() == "[-5, 10]"
    assert Bound(1 / 30, None).describe() == f"[{1 / 30!r}, inf)"        # never rounded
    assert Bound(None, 2000.0, hi_open=True).describe() == "(-inf, 2000)"
    with pytest.raises(ValueError):
        interval("0 to 1")


def test_arrays_name_the_first_bad_element():
    assert np.array_equal(check_array("phi", [0.5, 0.6], interval("(0.1, 1)")), [0.5, 0.6])
    with pytest.raises(errors.ValidationError, match=r"phi = 1.2 is out of range; allowed \(0.1, 1\)"):
        check_array("phi", [0.5, 1.2, 3.0], interval("(0.1, 1)"))
    with pytest.raises(errors.ValidationError, match="phi = nan is not finite"):
        check_array("phi", np.array([np.nan]), interval("(0.1, 1)"))
    with pytest.raises(errors.ValidationError, match="is not a number"):
        check_array("phi", ["a"], interval("(0.1, 1)"))


def test_require_and_units():
    assert require({"a": 1}, "a", "spec: [rate]") == 1
    with pytest.raises(errors.ValidationError, match=r"^spec: \[rate\] alpha is required$"):
        require({}, "alpha", "spec: [rate]")
    assert [unit_of(n) for n in ("top_size_mm", "Eb_J_per_kg", "xE0_Jmm_per_kg", "settle_time_s",
                                 "density_g_cm3", "filling_J", "A_per_min")] == \
        ["mm", "J/kg", "J*mm/kg", "s", "g/cm3", "", "1/min"]


def test_old_names_still_import():
    from pygrind.breakage.headline import ConvergenceWarning
    from pygrind.breakage.params import BreakageParameterError
    from pygrind.config import ConfigError
    from pygrind.energy.store import EnergyDataError
    from pygrind.grind.population import MassBalanceError
    from pygrind.scaleup.austin import AustinError
    assert (ConfigError, BreakageParameterError, AustinError, EnergyDataError, MassBalanceError,
            ConvergenceWarning) == (errors.ConfigError, errors.BreakageParameterError, errors.AustinError,
                                    errors.EnergyDataError, errors.MassBalanceError, errors.ConvergenceWarning)


# ----------------------------------------------------------------------------- atomic writer
def test_atomic_write_replaces_a_symlink_instead_of_following_it(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    link = tmp_path / "out.json"
    link.symlink_to(victim)
    atomic_write_json(link, {"a": 1})
    assert victim.read_text() == "keep me"                       # the link's target is untouched
    assert not link.is_symlink() and json.loads(link.read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json", "victim.txt"]   # no temporary left


def test_atomic_write_replaces_whole_files_and_leaves_nothing_on_failure(tmp_path):
    p = tmp_path / "t.txt"
    atomic_write_text(p, "old")
    atomic_write_bytes(p, b"new\n")
    assert p.read_bytes() == b"new\n"
    assert oct(p.stat().st_mode & 0o777) == oct(0o666 & ~_umask())
    with pytest.raises(TypeError):
        atomic_write_json(p, {"x": object()})                    # not serialisable: nothing written
    assert p.read_bytes() == b"new\n" and [q.name for q in tmp_path.iterdir()] == ["t.txt"]
    with pytest.raises(FileNotFoundError):
        atomic_write_text(tmp_path / "no" / "such" / "dir.txt", "x")


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def test_safe_open_for_write_refuses_a_symlink(tmp_path):
    victim = tmp_path / "victim.log"
    victim.write_text("keep me")
    (tmp_path / "point.log").symlink_to(victim)
    with pytest.raises(OSError):
        safe_open_for_write(tmp_path / "point.log")
    assert victim.read_text() == "keep me"
    with safe_open_for_write(tmp_path / "real.log") as f:
        f.write("a\n")
    with safe_open_for_write(tmp_path / "real.log", append=True) as f:
        f.write("b\n")
    assert (tmp_path / "real.log").read_text() == "a\nb\n"


# ----------------------------------------------------------------------------- SIGTERM
def test_sigterm_becomes_terminated_and_the_old_handler_comes_back():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Terminated) as e:
        with sigterm_as_interrupt():
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(100):           # the handler runs between bytecodes of the main thread
                pass
    assert isinstance(e.value, KeyboardInterrupt)
    assert signal.getsignal(signal.SIGTERM) is before
    restore = install_sigterm_as_interrupt()
    assert signal.getsignal(signal.SIGTERM) is not before
    restore()
    assert signal.getsignal(signal.SIGTERM) is before


def test_interrupts_deferred_until_the_block_ends():
    """A second stop while a run writes its record (a scheduler's SIGTERM after a sweep's SIGINT)
    is held until the block ends, then raised; without a signal nothing is raised."""
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    done = []
    with pytest.raises(Terminated):
        with interrupts_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):          # the handlers run between bytecodes of the main thread
                pass
            done.append("record written")
    assert done == ["record written"]
    assert {s: signal.getsignal(s) for s in before} == before
    with pytest.raises(KeyboardInterrupt) as e:
        with interrupts_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):
                pass
    assert type(e.value) is KeyboardInterrupt
    with interrupts_deferred():
        pass


def test_sigterm_handler_is_a_no_op_outside_the_main_thread():
    before = signal.getsignal(signal.SIGTERM)
    seen = []

    def worker():
        with sigterm_as_interrupt():
            seen.append(signal.getsignal(signal.SIGTERM))
        install_sigterm_as_interrupt()()
    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert seen == [before] and signal.getsignal(signal.SIGTERM) is before
