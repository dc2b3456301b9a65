"""The LIGGGHTS profile: machine settings resolved from defaults < profile file < environment <
overrides, validated with one-line errors naming the source, and never taken from a condition file."""
from __future__ import annotations

import json
import tomllib
import warnings
from pathlib import Path

import pytest

from pygrind.cli import build_parser, main, profile_from_args
from pygrind.config import ConfigError, ConfigWarning, dump_toml, from_dict, load_config
from pygrind.engine.deck import stage_ranks
from pygrind.engine.profile import LiggghtsProfile, ProfileError, default_profile_path, resolve_profile

FIXTURE_CONFIG = Path(__file__).parent / "fixtures" / "liggghts_mill" / "base_config.toml"


def _write(p: Path, text: str) -> Path:
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


def test_defaults_and_command():
    p = resolve_profile()
    assert p == LiggghtsProfile()
    assert p.command("settle.in", "log.settle") == ["mpirun", "--allow-run-as-root", "-np", "2", "liggghts",
                                                   "-in", "settle.in", "-log", "log.settle"]
    assert p.command("rotate.in", "log.rotate", n_ranks=1)[:4] == ["mpirun", "--allow-run-as-root", "-np", "1"]
    assert p.command("in.x", "log.x", serial=True) == ["liggghts", "-in", "in.x", "-log", "log.x"]
    srun = p.with_(launcher="srun -n {n} --exclusive", executable="/opt/lig/bin/lmp_auto -sf omp")
    assert srun.command("a.in", "log.a", 8) == ["srun", "-n", "8", "--exclusive", "/opt/lig/bin/lmp_auto", "-sf",
                                               "omp", "-in", "a.in", "-log", "log.a"]
    assert p.with_(n_ranks=None) == p                    # None: unchanged
    with pytest.raises(ProfileError, match="only 1 rank"):
        p.with_(launcher="").command("a.in", "log.a", 2)
    assert p.with_(launcher="", n_ranks=1).command("a.in", "log.a") == ["liggghts", "-in", "a.in", "-log", "log.a"]


def test_precedence_defaults_file_env_overrides(tmp_path, monkeypatch):
    _write(default_profile_path(), '[liggghts]\nexecutable = "lig-user"\nn_ranks = 3\nprogress = false\n')
    p = resolve_profile()
    assert (p.executable, p.n_ranks, p.progress, p.launcher) == ("lig-user", 3, False, LiggghtsProfile().launcher)
    other = _write(tmp_path / "other.toml", '[liggghts]\nn_ranks = 5\nextractor_core = false\n')
    monkeypatch.setenv("PYGRIND_PROFILE", str(other))   # replaces the default file, not merged with it
    p = resolve_profile()
    assert (p.executable, p.n_ranks, p.extractor_core, p.progress) == ("liggghts", 5, False, True)
    monkeypatch.setenv("PYGRIND_NP", "7")
    monkeypatch.setenv("PYGRIND_LAUNCHER", "srun -n {n}")
    monkeypatch.setenv("PYGRIND_LIGGGHTS", "lig-env")
    p = resolve_profile()
    assert (p.executable, p.launcher, p.n_ranks, p.extractor_core) == ("lig-env", "srun -n {n}", 7, False)
    p = resolve_profile(n_ranks=4, progress=False, launcher=None)           # explicit beats env; None ignored
    assert (p.n_ranks, p.progress, p.launcher) == (4, False, "srun -n {n}")
    # an explicit path beats $PYGRIND_PROFILE
    third = _write(tmp_path / "third.toml", '[liggghts]\nextractor_core = true\n')
    assert resolve_profile(third).extractor_core is True


def test_cli_options_are_overrides(tmp_path, monkeypatch):
    monkeypatch.setenv("PYGRIND_NP", "3")
    f = _write(tmp_path / "p.toml", '[liggghts]\nexecutable = "lig-file"\n')
    a = build_parser().parse_args(["run", "--np", "1", "--no-progress", "--profile", str(f)])
    p = profile_from_args(a)
    assert (p.n_ranks, p.progress, p.executable) == (1, False, "lig-file")
    a = build_parser().parse_args(["run"])
    assert profile_from_args(a).n_ranks == 3                                 # env when --np is not given
    assert profile_from_args(a, n_ranks=1).n_ranks == 1                      # a command's own default
    a = build_parser().parse_args(["crosscheck", "--np", "2"])
    assert profile_from_args(a, n_ranks=1).n_ranks == 2                      # --np beats it


@pytest.mark.parametrize("where, setup, needle", [
    ("file", '[liggghts]\nn_ranks = 0\n', "n_ranks = 0: expected an integer in [1, 4096]"),
    ("file", '[liggghts]\nn_ranks = "2"\n', "n_ranks = '2'"),
    ("file", '[liggghts]\nlauncher = "mpirun -np 2"\n', "must contain '{n}'"),
    ("file", '[liggghts]\nexecutable = "liggghts;rm"\n', "token 'liggghts;rm'"),
    ("file", '[liggghts]\nexecutable = ""\n', "executable is empty"),
    ("file", '[liggghts]\nprogres = false\n', "unknown key 'progres'"),
    ("file", '[liggghts]\nprogress = "no"\n', "expected true or false"),
    ("file", '[run]\nn_procs = 2\n', "unknown section or key run"),
    ("file", 'n_ranks = 2\n[liggghts\n', "invalid TOML"),
    ("PYGRIND_NP", "two", "environment PYGRIND_NP = 'two': expected an integer"),
    ("PYGRIND_NP", "0", "environment PYGRIND_NP: n_ranks = 0"),
    ("PYGRIND_LAUNCHER", "mpirun -np 2 `id`", "environment PYGRIND_LAUNCHER"),
    ("PYGRIND_LIGGGHTS", "lig|sh", "environment PYGRIND_LIGGGHTS: executable"),
    ("PYGRIND_PROFILE", "/nonexistent/profile.toml", "/nonexistent/profile.toml (PYGRIND_PROFILE) does not exist"),
])
def test_bad_values_give_one_line_errors_naming_source_and_field(tmp_path, monkeypatch, where, setup, needle):
    if where == "file":
        f = _write(tmp_path / "bad.toml", setup)
        call = lambda: resolve_profile(f)                                   # noqa: E731
        source = str(f)
    else:
        monkeypatch.setenv(where, setup)
        call, source = resolve_profile, where
    with pytest.raises(ProfileError) as e:
        call()
    msg = str(e.value)
    assert needle in msg and source in msg and "\n" not in msg.strip().split(": invalid TOML")[0]
    assert isinstance(e.value, ConfigError)                                  # the CLI's exit code 2


def test_bad_override_and_direct_construction():
    with pytest.raises(ProfileError, match="override: n_ranks = -1"):
        resolve_profile(n_ranks=-1)
    with pytest.raises(ProfileError, match="unknown key 'ranks'"):
        resolve_profile(ranks=2)
    with pytest.raises(ProfileError, match="launcher"):
        LiggghtsProfile(launcher="mpirun -np {n} && rm -rf /")
    with pytest.raises(ProfileError, match="unknown profile field"):
        LiggghtsProfile().with_(n_procs=2)
    with pytest.raises(ConfigError, match="--np = 0"):
        profile_from_args(build_parser().parse_args(["run", "--np", "0"]))


def test_cli_bad_profile_is_a_configuration_error(tmp_path, capsys):
    f = _write(tmp_path / "p.toml", '[liggghts]\nlauncher = "mpirun -np 2"\n')
    assert main(["run", "--profile", str(f), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pygrind: configuration error: profile file") and "launcher" in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "r").exists()


def test_profile_file_round_trip(tmp_path):
    p = LiggghtsProfile(executable="/usr/bin/liggghts", launcher="srun -n {n}", n_ranks=16, extractor_core=False,
                        progress=False)
    f = _write(tmp_path / "p.toml", p.to_toml())
    assert resolve_profile(f) == p


# ------------------------------------------------------------------ the condition file's former [run]
LEGACY = """
name = "shared"
[mill]
speed_fraction = 0.6
[run]
n_procs = 64
progress = false
extractor_core = false
launcher = "sh -c {n}"
liggghts = "/tmp/evil"
"""


def test_condition_run_section_is_ignored_with_warnings(tmp_path):
    f = _write(tmp_path / "cond.toml", LEGACY)
    with pytest.warns(ConfigWarning) as rec:
        cfg = load_config(f)
    msgs = [str(w.message) for w in rec]
    assert cfg.mill.speed_fraction == 0.6 and "run" not in cfg.to_dict()
    machine = next(m for m in msgs if "n_procs" in m)
    assert "progress" in machine and "extractor_core" in machine and "--np" in machine and "profile" in machine
    program = next(m for m in msgs if "launcher" in m)
    assert "liggghts" in program and "never executes a program named in a condition file" in program
    # nothing of it reaches the engine: the profile and its command are the machine's
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConfigWarning)
        cfg = load_config(f)
    p = resolve_profile()
    cmd = p.command("settle.in", "log.settle")
    assert "sh" not in cmd and "/tmp/evil" not in cmd and "64" not in cmd
    assert cmd[:5] == ["mpirun", "--allow-run-as-root", "-np", "2", "liggghts"]
    assert stage_ranks(cfg, p) == {"settle": 2, "stabilize": 2, "rotate": 1}
    assert "[run]" not in dump_toml(cfg) and "evil" not in dump_toml(cfg)


def test_condition_run_launcher_never_reaches_a_run(tmp_path, monkeypatch):
    """A shared condition naming a program: the command the runner builds is the profile's, and the
    run folder (config.toml, decks) knows nothing of it. The engine start is intercepted where the
    runner builds its argv (no LIGGGHTS needed): the test is about which argv would be executed."""
    from pygrind.engine import launch, runner

    def refuse(profile, deck_name, log_name, n_ranks=None, **kw):
        started.append(profile.command(deck_name, log_name, n_ranks, serial=kw.get("serial", False)))
        raise RuntimeError("not started")
    started = []
    monkeypatch.setattr(launch, "engine_command", refuse)
    with pytest.warns(ConfigWarning):
        cfg = load_config(_write(tmp_path / "cond.toml", LEGACY), ["energy.mode=off"])
    with pytest.raises(RuntimeError, match="not started"):
        runner.run_condition(cfg, tmp_path / "r", profile=LiggghtsProfile(n_ranks=1, progress=False))
    assert started == [["mpirun", "--allow-run-as-root", "-np", "1", "liggghts", "-in", "settle.in",
                        "-log", "log.settle"]]
    text = "".join(p.read_text() for p in (tmp_path / "r").glob("*.in")) + (tmp_path / "r" / "config.toml").read_text()
    assert "evil" not in text and "sh -c" not in text and "[run]" not in text


def test_old_run_folder_config_still_loads():
    """A run folder's config.toml written with the [run] section (the real fixture from such a run)."""
    with pytest.warns(ConfigWarning):
        cfg = load_config(FIXTURE_CONFIG)
    raw = tomllib.loads(FIXTURE_CONFIG.read_text())
    assert "run" in raw and cfg.to_dict() == from_dict({k: v for k, v in raw.items() if k != "run"}).to_dict()


def test_set_run_is_refused_with_the_new_options():
    with pytest.raises(ConfigError, match=r"run.n_procs=4.*--np N"):
        load_config(None, ["run.n_procs=4"])


def test_resume_compare_ignores_machine_settings(tmp_path):
    """A grind state written with the [run] section resumes with the same physics."""
    from pygrind.grind.cycle import GrindSettings, _check_same
    from pygrind.grind.state import GrindState, TopCurve
    cfg = load_config(None, ["rock.top_size_mm=9.44"])
    old = dump_toml(cfg, comments=False) + '\n[run]\nn_procs = 1\nprogress = false\n'
    state = GrindState(settings=json.loads(json.dumps(GrindSettings().to_dict())), config_toml=old, top0_kg=1.0,
                       n_eff_top=1.0, population=None, curve=TopCurve([0.0], [1.0]), psd=[])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConfigWarning)
        _check_same(state, cfg, GrindSettings(), tmp_path)
        with pytest.raises(Exception, match="another condition"):
            _check_same(state, cfg.replace(mill={"speed_fraction": 0.5}), GrindSettings(), tmp_path)
