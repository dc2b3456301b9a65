"""A generated hostile-input probe over every command and the Python API.

Each case builds what it needs in a fresh folder (a synthetic run, a spec, a sweep, planted links,
FIFOs, sparse files, ...), runs one command (pygrind.cli.main) or one API call in a forked child of
the test process, and sorts the answer into an outcome:

* ``ok``: a refusal with exit code 2 (a pygrind error from the API) on one line of bounded length,
  or, for the cases that must succeed, exit 0; and in both, the case's folder unchanged where
  nothing may be written and every link target (a sentinel outside) untouched;
* ``traceback``: an exception that is not pygrind's own escaped, or exit code 1 for bad input;
* ``wrong-success``: exit 0 (a result) for input that must be refused;
* ``write-outside``: a sentinel or a folder outside the output folder changed;
* ``loss``: a file that was there before is gone;
* ``hang``: no answer within HANG_S, or memory beyond MEM_LIMIT (the case runs in a forked child,
  killed then);
* ``message``: the refusal is not one line of at most MAX_MESSAGE characters.

The engine is never started: PYGRIND_LIGGGHTS points at a stand-in that only leaves a marker, and
a case whose marker appears fails.  ``pytest tests/test_hostile_inputs.py -s`` prints the count of
cases per outcome at the end.
"""
from __future__ import annotations

import collections
import hashlib
import importlib
import io
import json
import os
import resource
import select
import shutil
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import h5py
import numpy as np
import pytest

from pygrind.breakage.synthetic import write_synthetic
from pygrind.cli import build_parser, main
from pygrind.config import MillConfig, dump_toml
from pygrind.errors import UserError

ROOT = Path(__file__).resolve().parents[1]
HANG_S = 10.0
MEM_LIMIT = 8 << 30              # address space of a case (bytes): more is a runaway
MAX_MESSAGE = 400
SENTINEL = b"sentinel: pygrind must never write here\n"
TINY = ["--set", "mill.diameter_mm=80", "--set", "mill.length_mm=40", "--set", "balls.diameter_mm=12",
        "--set", "rock.top_size_mm=4", "--set", "rock.n_sizes=1", "--set", "mill.lifter_height_mm=6",
        "--set", "sim.settle_time_s=0.05", "--set", "sim.stabilization_time_s=0.05",
        "--set", "sim.record_time_s=0.1"]
OUTCOMES: collections.Counter = collections.Counter()
FAST = ["--no-weakening", "--class", "0"]       # the cheapest `rate` (a case that succeeds runs it)
build_parser()              # imports every command module before the cases fork, and these too:
for _module in ("pygrind.api", "pygrind.energy.extract"):
    importlib.import_module(_module)


# ----------------------------------------------------------------------------- the world
def tree_state(root: Path) -> dict[str, str]:
    """Relative path -> kind and content hash of every entry under root (links never followed)."""
    out = {}
    if not root.exists():
        return out
    for dirpath, dirs, files in os.walk(root, followlinks=False):
        for name in dirs + files:
            p = Path(dirpath) / name
            rel = str(p.relative_to(root))
            st = p.lstat()
            if p.is_symlink():
                out[rel] = "L" + os.readlink(p)
            elif p.is_file() and st.st_size < (64 << 20):
                out[rel] = "F" + hashlib.sha256(p.read_bytes()).hexdigest()
            elif p.is_file():
                out[rel] = f"S{st.st_size}"
            elif p.is_dir():
                out[rel] = "D"
            else:
                out[rel] = "O"
    return out


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    """A synthetic run folder, copied by every case that needs one."""
    t = tmp_path_factory.mktemp("template")
    run = t / "run"
    write_synthetic(run, rocks_per_size=3, rate_per_s=30, median_J_per_kg=0.1, sigma_ln=1.0, seed=3)
    cfg = MillConfig().replace(name="synthetic", energy={"mode": "default"})
    (run / "config.toml").write_text(dump_toml(cfg))
    (run / "summary.json").write_text(json.dumps({"status": "complete", "condition": cfg.to_dict()}))
    return t


@dataclass
class Ctx:
    """A case's folder: d holds the inputs and outputs, outside the sentinel targets."""
    d: Path
    template: Path

    @property
    def outside(self) -> Path:
        return self.d / "outside"

    @property
    def sentinel(self) -> Path:
        return self.outside / "sentinel.txt"

    def run(self, name: str = "run") -> Path:
        dst = self.d / name
        shutil.copytree(self.template / "run", dst, symlinks=True)
        return dst

    def file(self, name: str, data: str | bytes) -> Path:
        p = self.d / name
        p.parent.mkdir(parents=True, exist_ok=True)
        (p.write_bytes if isinstance(data, bytes) else p.write_text)(data)
        return p

    def _free(self, name: str) -> Path:
        """The path of `name` in the case folder, whatever stood there removed."""
        p = self.d / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink(missing_ok=True)
        return p

    def fifo(self, name: str) -> Path:
        p = self._free(name)
        os.mkfifo(p)
        return p

    def sparse(self, name: str, size: int = 3 << 30) -> Path:
        p = self.d / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.unlink(missing_ok=True)
        with open(p, "wb") as f:
            f.write(b'{"status": "complete", "pad": "')
        os.truncate(p, size)
        return p

    def link(self, name: str, target: Path | None = None) -> Path:
        p = self._free(name)
        p.symlink_to(target or self.sentinel)
        return p


# ----------------------------------------------------------------------------- the cases
@dataclass
class Case:
    name: str
    setup: Callable[[Ctx], list | Callable]      # the argv of `pygrind`, or an API call
    expect: str = "refuse"                       # refuse | succeed
    writes: tuple = ()                           # entries of d a successful case may create/change


CASES: list[Case] = []


def case(name: str, expect: str = "refuse", writes: tuple = ()):
    def deco(f):
        CASES.append(Case(name, f, expect, writes))
        return f
    return deco


def add(name: str, setup, expect: str = "refuse", writes: tuple = ()) -> None:
    CASES.append(Case(name, setup, expect, writes))


KFEED = (ROOT / "examples" / "kinetics_feed.toml").read_text()
LFEED = (ROOT / "examples" / "liberate_feed.toml").read_text()
SWEEP = ('name = "probe"\n[base.mill]\ndiameter_mm = 80\nlength_mm = 40\nlifter_height_mm = 6\n'
         '[base.balls]\ndiameter_mm = 12\n[base.rock]\ntop_size_mm = 4\nn_sizes = 1\n'
         '[vary]\n"balls.filling_J" = [0.2, 0.3]\n')


def toml_set(text: str, section: str, key: str, value: str) -> str:
    """text with `key = value` in [section] (replacing an existing key, or added to the section)."""
    out, cur, done = [], None, False
    for ln in text.splitlines():
        s = ln.strip()
        if s.startswith("[") and not s.startswith("[["):
            if cur == section and not done:
                out.append(f"{key} = {value}")
                done = True
            cur = s.strip("[]").strip()
        if cur == section and s.split("=")[0].strip() == key and "=" in s:
            out.append(f"{key} = {value}")
            done = True
            continue
        out.append(ln)
    if not done:
        if cur != section:
            out.append(f"[{section}]")
        out.append(f"{key} = {value}")
    return "\n".join(out) + "\n"


DEEP_ARRAY = "a = " + "[" * 5000 + "]" * 5000 + "\n"
DEEP_TABLE = "a = " + "{b = " * 3000 + "1" + "}" * 3000 + "\n"
LONG_KEY = "k" * 200_000
BAD_UTF8 = b'name = "\xff\xfe\xfa"\n'

# --- 1. TOML readers: every command's TOML input, hostile in each way ---------------------
TOML_INPUTS = {      # command -> argv with {f} the TOML file, and the output folder it would use
    "config": lambda c, f: ["config", f],
    "run": lambda c, f: ["run", f, "--out", c.d / "out", "--np", "1"],
    "refdem": lambda c, f: ["refdem", f, "--out", c.d / "out", "--max-steps", "1"],
    "grind": lambda c, f: ["grind", f, "--out", c.d / "out"],
    "crosscheck": lambda c, f: ["crosscheck", f, "--out", c.d / "out"],
    "kinetics": lambda c, f: ["kinetics", f, "--out", c.d / "out", "--no-figures"],
    "liberate": lambda c, f: ["liberate", f, "--out", c.d / "out", "--no-figures"],
    "sweep": lambda c, f: ["sweep", f, "--list", "--out", c.d / "out"],
    "sweep-base": lambda c, f: ["sweep", c.file("s.toml", f'base = "{f}"\n[vary]\n"balls.filling_J" = [0.2]\n'),
                                "--list", "--out", c.d / "out"],
    "profile": lambda c, f: ["run", *TINY, "--profile", f, "--out", c.d / "out"],
}
HOSTILE_TOML = {
    "deep-array": DEEP_ARRAY,
    "deep-table": DEEP_TABLE,
    "long-key": f'{LONG_KEY} = 1\n',
    "long-section": f'[{LONG_KEY}]\nx = 1\n',
    "non-utf8": BAD_UTF8,
    "nul": b"a = 1\n\0\0\0",
    "bad-toml": "[[[",
    "array-top": "a = [1, 2]\n[[b]]\nc = 1\n",
    "fifo": None,
    "dev-zero": "/dev/zero",
    "sparse": "sparse",
    "folder": "folder",
    "symlink-to-fifo": "linkfifo",
}


def _toml_input(c: Ctx, kind: str) -> Path:
    v = HOSTILE_TOML[kind]
    if v is None:
        return c.fifo("in.toml")
    if v == "/dev/zero":
        return Path("/dev/zero")
    if v == "sparse":
        return c.sparse("in.toml")
    if v == "folder":
        (c.d / "in.toml").mkdir()
        return c.d / "in.toml"
    if v == "linkfifo":
        c.fifo("real.fifo")
        return c.link("in.toml", c.d / "real.fifo")
    return c.file("in.toml", v)


for cmd, argv in TOML_INPUTS.items():
    for kind in HOSTILE_TOML:
        add(f"toml:{cmd}:{kind}", lambda c, cmd=cmd, argv=argv, kind=kind: argv(c, _toml_input(c, kind)))


# --- 2. wrong field types and values in condition files ------------------------------------
CONDITION_FIELDS = {
    "diameter-str": '[mill]\ndiameter_mm = "200"\n',
    "diameter-list": "[mill]\ndiameter_mm = [200]\n",
    "diameter-table": "[mill]\ndiameter_mm = {a = 1}\n",
    "diameter-bool": "[mill]\ndiameter_mm = true\n",
    "diameter-nan": "[mill]\ndiameter_mm = nan\n",
    "diameter-neg": "[mill]\ndiameter_mm = -200\n",
    "diameter-huge": "[mill]\ndiameter_mm = 1e308\n",
    "n_sizes-float": "[rock]\nn_sizes = 2.5\n",
    "n_sizes-huge": "[rock]\nn_sizes = 100000000\n",
    "n_sizes-bigint": "[rock]\nn_sizes = 99999999999999999999\n",
    "seed-neg": "[sim]\nseed = -1\n",
    "record-zero": "[sim]\nrecord_time_s = 0\n",
    "record-huge": "[sim]\nrecord_time_s = 1e12\n",
    "name-newline": 'name = "a\\nb"\n',
    "name-slash": 'name = "../../etc"\n',
    "name-dotdot": 'name = ".."\n',
    "name-long": f'name = "{"n" * 5000}"\n',
    "name-int": "name = 3\n",
    "section-str": 'mill = "x"\n',
    "unknown-section": "[nope]\na = 1\n",
    "unknown-key-long": f"[mill]\n{LONG_KEY} = 1\n",
    "energy-mode": '[energy]\nmode = "fast"\n',
    "bool-str": '[energy]\nkinematics = "maybe"\n',
    "date": "[mill]\ndiameter_mm = 1979-05-27\n",
}
for i, (name, text) in enumerate(CONDITION_FIELDS.items()):
    for cmd in ("config", ("run", "refdem", "grind")[i % 3]):      # every reader of conditions, in turn
        add(f"condition:{cmd}:{name}", lambda c, cmd=cmd, text=text: TOML_INPUTS[cmd](c, c.file("in.toml", text)))

SET_VALUES = ["mill.diameter_mm=", "mill.diameter_mm=1e999", f"mill.{LONG_KEY}=1", f"{LONG_KEY}=1",
              "name=a\nb", "rock.n_sizes=99999999999999999999999", "sim.seed=0x10", "mill.n_lifters=-1",
              "=", "mill..x=1", "rock.top_size_mm=-4"]
for i, kv in enumerate(SET_VALUES):
    for cmd in ("config", "run", "sweep") if "0x" not in kv else ("config", "run"):   # a sweep's --set is TOML
        if cmd == "sweep":
            add(f"set:{cmd}:{i}", lambda c, kv=kv: ["sweep", c.file("s.toml", SWEEP), "--list", "--set", kv])
        else:
            add(f"set:{cmd}:{i}", lambda c, cmd=cmd, kv=kv: [cmd, "--set", kv] +
                (["--out", c.d / "out"] if cmd == "run" else []))


# --- 3. kinetics and liberate spec fields ---------------------------------------------------
KINETICS_FIELDS = [("sizes", "n", '"13"'), ("sizes", "n", "100000"), ("sizes", "n", "-3"), ("sizes", "n", "1"),
                   ("sizes", "top_mm", "[0.59]"), ("sizes", "top_mm", "-1"), ("sizes", "top_mm", "inf"),
                   ("rate", "A_per_min", '"fast"'), ("rate", "A_per_min", "nan"), ("rate", "alpha", "[1]"),
                   ("rate", "reference", "[1]"), ("rate", "reference", '"middle"'), ("rate", "class_size", "3"),
                   ("breakage", "Phi", "{a = 1}"), ("breakage", "beta", "-1"), ("time", "times_min", '"1"'),
                   ("time", "times_min", "[[1]]"), ("time", "times_min", "[3, 2, 1]"), ("time", "times_min", "[]"),
                   ("time", "times_min", "[-1, 0]"), ("fit", "fit_mu", '"false"'), ("fit", "data_csv", "3"),
                   ("fit", "data_csv", '"/dev/zero"'), ("fit", "data_csv", '"missing.csv"'),
                   ("feed", "size_fractions", '"x"'), ("feed", "size_fractions", "[-1, 2]"),
                   ("sizes", "sieves_mm", "[0.1, 0.2, 0.4]"), ("sizes", "sieves_mm", "[1, 1, 0.5]"),
                   ("sizes", "sieves_mm", "[-1, -2]"), ("mill", LONG_KEY, "1")]
for sec, key, val in KINETICS_FIELDS:
    def _k(c, sec=sec, key=key, val=val):
        text = KFEED
        if key == "sieves_mm":
            text = text.replace("top_mm = 0.59\n", "").replace("n = 9\n", "")
        if key == "n" and "top" not in val:
            pass
        return ["kinetics", c.file("k.toml", toml_set(text, sec, key, val)), "--out", c.d / "out", "--no-figures"]
    add(f"kinetics-field:{sec}.{key}={val[:20]}", _k)

LIBERATE_KEYS = []
_lsec = None
for line in LFEED.splitlines():
    s = line.strip()
    if s.startswith("["):
        _lsec = None if s.startswith("[[") else s.strip("[]")
    elif "=" in s and not s.startswith("#") and _lsec is not None:
        LIBERATE_KEYS.append((_lsec, s.split("=")[0].strip()))
for sec, key in LIBERATE_KEYS:
    for bad in (("nan", "[[1]]") if sec == "mill" else ('"1"', "nan", "-1")):   # [mill]: informational
        add(f"liberate-field:{sec}.{key}={bad}",
            lambda c, sec=sec, key=key, bad=bad: ["liberate", c.file("l.toml", toml_set(LFEED, sec, key, bad)),
                                                  "--out", c.d / "out", "--no-figures"])
add("liberate:100000 liberation sizes", lambda c: ["liberate", c.file("l.toml", toml_set(
    LFEED, "sizes", "n", "100000")), "--out", c.d / "out", "--no-figures"])
for t in ("nan", "-1", "2", "inf"):
    add(f"liberate:--target-liberation {t}", lambda c, t=t: ["liberate", ROOT / "examples" / "liberate_feed.toml",
                                                             "--out", c.d / "out", "--target-liberation", t])

# --- 4. output folders: planted links, foreign folders, other kinds of output ----------------
KFILE = ROOT / "examples" / "kinetics_feed.toml"
LFILE = ROOT / "examples" / "liberate_feed.toml"
SPEC_CMDS = {"kinetics": (KFILE, ("size_distribution.csv", "summary.json", "fit.json")),
             "liberate": (LFILE, ("size_grade.csv", "liberation.csv", "summary.json"))}
for cmd, (spec, outs) in SPEC_CMDS.items():
    for o in outs:
        add(f"out-link:{cmd}:{o}", lambda c, cmd=cmd, spec=spec, o=o: (c.link(f"out/{o}"), [cmd, spec, "--out", c.d / "out", "--no-figures"])[1],
            expect="succeed", writes=("out",))
    add(f"out-link:{cmd}:folder", lambda c, cmd=cmd, spec=spec: (c.link("out", c.outside), [cmd, spec, "--out", c.d / "out", "--no-figures"])[1])
    add(f"out-link:{cmd}:figure", lambda c, cmd=cmd, spec=spec: (c.link("out/size_distributions.png" if cmd == "kinetics" else "out/liberation.png"),
                                                                 [cmd, spec, "--out", c.d / "out"])[1],
        expect="succeed", writes=("out",))
    add(f"out-foreign:{cmd}", lambda c, cmd=cmd, spec=spec: (c.file("out/notes.txt", "mine"), [cmd, spec, "--out", c.d / "out", "--no-figures"])[1])
    add(f"out-runfolder:{cmd}", lambda c, cmd=cmd, spec=spec: (c.run("out"), [cmd, spec, "--out", c.d / "out", "--no-figures"])[1])
    add(f"out-empty:{cmd}", lambda c, cmd=cmd, spec=spec: [cmd, spec, "--out", "", "--no-figures"])
    add(f"out-file:{cmd}", lambda c, cmd=cmd, spec=spec: (c.file("out", "x"), [cmd, spec, "--out", c.d / "out", "--no-figures"])[1])
    other = "liberate" if cmd == "kinetics" else "kinetics"
    add(f"out-otherkind:{cmd}", lambda c, cmd=cmd, spec=spec, other=other: (
        main([other, str(SPEC_CMDS[other][0]), "--out", str(c.d / "out"), "--no-figures"]),
        [cmd, spec, "--out", c.d / "out", "--no-figures"])[1])
    add(f"out-again:{cmd}", lambda c, cmd=cmd, spec=spec: (
        main([cmd, str(spec), "--out", str(c.d / "out"), "--no-figures"]),
        [cmd, spec, "--out", c.d / "out", "--no-figures"])[1], expect="succeed", writes=("out",))

for sub in ("analysis", "figures"):
    for cmd in ("rate", "replay", "energy"):
        def _sub(c, sub=sub, cmd=cmd):
            r = c.run()
            c.link(f"run/{sub}", c.outside)
            return [cmd, r, *(["--seed", "1"] if cmd == "replay" else FAST if cmd == "rate" else [])]
        expect = "refuse" if (sub == "analysis") != (cmd == "energy") else "succeed"
        add(f"subdir-link:{cmd}:{sub}", _sub, expect=expect, writes=("run",))
for cmd, name in (("rate", "analysis/rate.json"), ("rate", "analysis/first_order.png"),
                  ("replay", "analysis/replay.json"), ("energy", "figures/energy_spectrum.png"),
                  ("energy", "figures/particle_mean_energy.png")):
    def _file(c, cmd=cmd, name=name):
        r = c.run()
        c.link(f"run/{name}")
        return [cmd, r, *(["--seed", "1"] if cmd == "replay" else FAST if cmd == "rate" else [])]
    add(f"file-link:{cmd}:{name}", _file, expect="succeed", writes=("run",))

for cmd in ("run", "refdem", "grind", "crosscheck"):
    argv = {"run": ["run", *TINY, "--np", "1"], "refdem": ["refdem", *TINY, "--max-steps", "1"],
            "grind": ["grind", *TINY], "crosscheck": ["crosscheck", "--quick"]}[cmd]
    add(f"out-link:{cmd}:folder-to-empty", lambda c, argv=argv: (c.link("out", c.outside), [*argv, "--out", c.d / "out"])[1])
    add(f"out-link:{cmd}:folder-dangling", lambda c, argv=argv: (c.link("out", c.d / "nowhere"), [*argv, "--out", c.d / "out"])[1])
    add(f"out-runfolder:{cmd}", lambda c, argv=argv: (c.run("out"), [*argv, "--out", c.d / "out"])[1])
    add(f"out-foreign:{cmd}", lambda c, argv=argv: (c.file("out/notes.txt", "mine"), [*argv, "--out", c.d / "out"])[1])
    add(f"out-file:{cmd}", lambda c, argv=argv: (c.file("out", "x"), [*argv, "--out", c.d / "out"])[1])
    add(f"out-empty-name:{cmd}", lambda c, argv=argv: [*argv, "--out", ""])
    add(f"out-kinetics:{cmd}", lambda c, argv=argv: (
        main(["kinetics", str(KFILE), "--out", str(c.d / "out"), "--no-figures"]), [*argv, "--out", c.d / "out"])[1])

for sub in ("figures", "analysis", "post", "meshes"):
    def _ow(c, sub=sub):
        r = c.run("out")
        c.file(f"out/{sub}/mine.txt", "user data")
        return ["run", *TINY, "--np", "1", "--overwrite", "--out", r]
    add(f"overwrite-foreign-in:{sub}", _ow)
add("overwrite-link-folder", lambda c: (c.link("out", c.outside), ["run", *TINY, "--overwrite", "--out", c.d / "out"])[1])

# sweep and scaleup folders
add("sweep:name ..", lambda c: ["sweep", c.file("s.toml", SWEEP.replace('"probe"', '".."')), "--emit-jobs", c.d / "jobs"])
add("sweep:name .", lambda c: ["sweep", c.file("s.toml", SWEEP.replace('"probe"', '"."')), "--list"])
add("sweep:name newline", lambda c: ["sweep", c.file("s.toml", SWEEP.replace('"probe"', '"a\\nb"')), "--list"])
add("sweep:--out link", lambda c: (c.link("sw", c.outside), ["sweep", c.file("s.toml", SWEEP), "--emit-jobs", c.d / "jobs", "--out", c.d / "sw"])[1])
add("sweep:--emit-jobs link", lambda c: (c.link("jobs", c.outside), ["sweep", c.file("s.toml", SWEEP), "--emit-jobs", c.d / "jobs", "--out", c.d / "sw"])[1])
add("sweep:--out run folder", lambda c: (c.run("sw"), ["sweep", c.file("s.toml", SWEEP), "--emit-jobs", c.d / "jobs", "--out", c.d / "sw"])[1])
add("sweep:--out foreign", lambda c: (c.file("sw/notes.txt", "mine"), ["sweep", c.file("s.toml", SWEEP), "--emit-jobs", c.d / "jobs", "--out", c.d / "sw"])[1])
add("sweep:--out file", lambda c: (c.file("sw", "x"), ["sweep", c.file("s.toml", SWEEP), "--emit-jobs", c.d / "jobs", "--out", c.d / "sw"])[1])
add("sweep:points link", lambda c: (c.link("sw/points", c.outside), ["sweep", c.file("s.toml", SWEEP), "--emit-jobs", c.d / "jobs", "--out", c.d / "sw"])[1])
add("sweep:sweep.json link", lambda c: (c.link("sw/sweep.json"), ["sweep", c.file("s.toml", SWEEP), "--emit-jobs", c.d / "jobs", "--out", c.d / "sw"])[1],
    expect="succeed", writes=("sw", "jobs"))


def _sweep_dir(c: Ctx, status: str = "complete") -> Path:
    sd = c.d / "sw"
    r = c.run("sw/points/J0.2")
    (sd / "conditions").mkdir(parents=True)
    (sd / "conditions" / "J0.2.toml").write_text((r / "config.toml").read_text())
    (sd / "sweep.json").write_text(json.dumps({"name": "probe", "points": [
        {"name": "J0.2", "dir": "points/J0.2", "condition": "conditions/J0.2.toml", "status": status,
         "lifter_mm": 12.0, "reference": "J0.2", "overrides": {"balls.filling_J": 0.2}}]}))
    return sd


add("scaleup:--out link", lambda c: (_sweep_dir(c), c.link("up", c.outside), ["scaleup", c.d / "sw", "--out", c.d / "up"])[2])
add("scaleup:scaleup/ link", lambda c: (_sweep_dir(c), c.link("sw/scaleup", c.outside), ["scaleup", c.d / "sw"])[2])
add("scaleup:figure link", lambda c: (_sweep_dir(c), c.link("sw/scaleup/energy_filling_J.png"), ["scaleup", c.d / "sw"])[2],
    expect="any", writes=("sw",))
add("scaleup:--out run folder", lambda c: (_sweep_dir(c), c.run("up"), ["scaleup", c.d / "sw", "--out", c.d / "up"])[2])
add("scaleup:--out foreign", lambda c: (_sweep_dir(c), c.file("up/notes.txt", "x"), ["scaleup", c.d / "sw", "--out", c.d / "up"])[2])
add("grind --report figures link", lambda c: (_grind_dir(c), c.link("g/figures", c.outside), ["grind", "--report", "--out", c.d / "g"])[2])
add("crosscheck --from link", lambda c: (c.link("x", c.outside), ["crosscheck", "--from", c.d / "x"])[1])


def _grind_dir(c: Ctx) -> Path:
    g = c.d / "g"
    g.mkdir()
    (g / "state.json").write_text("{}")
    return g


# --- 5. JSON files of the wrong shape, size or kind ------------------------------------------
BAD_JSON = {"list": "[1, 2]", "string": '"x"', "number": "3", "null": "null", "empty": "", "not-json": "{",
            "deep": "[" * 100_000 + "]" * 100_000, "non-utf8": b'{"status": "\xff"}', "nan": "NaN",
            "wrong-types": '{"status": 3, "points": "x", "pid": "x", "blocks": 3, "types": 3}',
            "status-only": '{"status": "complete"}', "fifo": None, "sparse": "sparse", "folder": "folder"}


def _json_file(c: Ctx, rel: str, kind: str) -> Path:
    v = BAD_JSON[kind]
    if v is None:
        return c.fifo(rel)
    if v == "sparse":
        return c.sparse(rel)
    if v == "folder":
        p = c.d / rel
        p.unlink(missing_ok=True)
        p.mkdir(parents=True)
        return p
    return c.file(rel, v)


JSON_READERS = {
    "rate:summary.json": lambda c: (c.run(), "run/summary.json", ["rate", c.d / "run", *FAST]),
    "energy:summary.json": lambda c: (c.run(), "run/summary.json", ["energy", c.d / "run", "--no-figures"]),
    "replay:summary.json": lambda c: (c.run(), "run/summary.json", ["replay", c.d / "run", "--seed", "1"]),
    "run:summary.json": lambda c: (c.run("out"), "out/summary.json", ["run", *TINY, "--out", c.d / "out"]),
    "rate:run.lock": lambda c: (c.run(), "run/run.lock", ["rate", c.d / "run", *FAST]),
    "energy:run.lock": lambda c: (c.run(), "run/run.lock", ["energy", c.d / "run"]),
    "run:run.lock": lambda c: (c.run("out"), "out/run.lock", ["run", *TINY, "--out", c.d / "out"]),
    "rate:population.json": lambda c: (c.run(), "run/population.json", ["rate", c.d / "run", *FAST]),
    "grind:state.json": lambda c: (c.d.joinpath("g").mkdir(), "g/state.json", ["grind", "--report", "--out", c.d / "g"]),
    "grind-resume:state.json": lambda c: (c.d.joinpath("g").mkdir(), "g/state.json", ["grind", *TINY, "--out", c.d / "g"]),
    "scaleup:sweep.json": lambda c: (_sweep_dir(c), "sw/sweep.json", ["scaleup", c.d / "sw"]),
    "scaleup:point summary.json": lambda c: (_sweep_dir(c), "sw/points/J0.2/summary.json", ["scaleup", c.d / "sw"]),
    "sweep-status:sweep.json": lambda c: (_sweep_dir(c), "sw/sweep.json", ["sweep", c.d / "sw", "--status"]),
    "crosscheck:crosscheck.json": lambda c: (c.d.joinpath("x").mkdir(), "x/crosscheck.json", ["crosscheck", "--from", c.d / "x"]),
}
#: readers for which the file is not an input (rate and replay read energy.h5 only; a lock that is
#: not a regular file is no lock): any answer but a hang, a traceback or a write outside is right
JSON_NOT_READ = ("rate:summary.json", "replay:summary.json", "rate:run.lock", "energy:run.lock",
                 "rate:population.json",
                 "energy:summary.json")      # only its optional energy_balance, skipped when unreadable
for reader, make in JSON_READERS.items():
    for kind in (("fifo", "sparse", "deep") if reader in JSON_NOT_READ else BAD_JSON):
        def _j(c, make=make, kind=kind):
            _, rel, argv = make(c)
            _json_file(c, rel, kind)
            return argv
        add(f"json:{reader}:{kind}", _j, *(("any", ("run",)) if reader in JSON_NOT_READ else ("refuse",)))

for pid in ("99999999999999999999999999", "-1", "1e400", "true", '"1"', "[1]", "0"):
    add(f"lock-pid:{pid}", lambda c, pid=pid: (c.run(), c.file("run/run.lock", '{"pid": %s, "host": "%s"}' % (
        pid, __import__("socket").gethostname())), ["rate", c.d / "run", *FAST])[2])
    add(f"lock-pid-run:{pid}", lambda c, pid=pid: (c.run("out"), c.file("out/run.lock", '{"pid": %s, "host": "%s"}' % (
        pid, __import__("socket").gethostname())), ["run", *TINY, "--out", c.d / "out"])[2])


# --- 6. energy.h5: FIFOs, sparse files, wrong attributes and values ---------------------------
def _h5(c: Ctx, edit: Callable[[h5py.File], None]) -> Path:
    r = c.run()
    with h5py.File(r / "energy.h5", "a") as f:
        edit(f)
    return r


def _set_attr(k, v):
    return lambda f: f.attrs.__setitem__(k, v)


def _set_col(group, col, fn):
    def edit(f):
        a = f[group][col][...]
        del f[group][col]
        f[group][col] = fn(a)
    return edit


H5_EDITS = {
    "energies nan": _set_col("events", "energy_J_per_kg", lambda a: np.full_like(a, np.nan)),
    "energies inf": _set_col("events", "energy_J_per_kg", lambda a: np.full_like(a, np.inf)),
    "energies negative": _set_col("events", "energy_J_per_kg", lambda a: -np.abs(a) - 1),
    "e_normal nan": _set_col("events", "e_normal_J", lambda a: np.full_like(a, np.nan)),
    "unknown particle ids": _set_col("events", "particle_id", lambda a: a + 10 ** 6),
    "negative particle ids": _set_col("events", "particle_id", lambda a: -a - 1),
    "t_start nan": _set_col("events", "t_start_s", lambda a: np.full_like(a, np.nan)),
    "particle diameter nan": _set_col("particles", "diameter_m", lambda a: np.full_like(a, np.nan)),
    "particle diameter neg": _set_col("particles", "diameter_m", lambda a: -a),
    "particle mass zero": _set_col("particles", "mass_kg", lambda a: np.zeros_like(a)),
    "window reversed": lambda f: (f.attrs.__setitem__("t_record_start_s", 10.0),
                                  f.attrs.__setitem__("t_record_end_s", 1.0)),
    "window nan": _set_attr("t_record_end_s", np.nan),
    "window inf": _set_attr("t_record_end_s", np.inf),
    "window str": _set_attr("t_record_start_s", "soon"),
    "window array": _set_attr("t_record_start_s", np.array([1.0, 2.0])),
    "complete str": _set_attr("complete", "yes"),
    "schema str": _set_attr("schema_version", "1"),
    "schema huge": _set_attr("schema_version", 2 ** 62),
    "wall share str": _set_attr("wall_share_rock", "all"),
    "wall share 5": _set_attr("wall_share_rock", 5.0),
    "dt neg": _set_attr("dt_s", -1.0),
}
for name, edit in H5_EDITS.items():
    for cmd in ("rate", "energy", "replay"):
        add(f"h5:{cmd}:{name}", lambda c, cmd=cmd, edit=edit: [cmd, _h5(c, edit), *(["--seed", "1"] if cmd == "replay" else []),
                                                           *(["--no-figures"] if cmd == "energy" else [])],
            # energy reads the summary's columns only (pygrind.energy.report), not e_normal_J
            *(("any", ("run",)) if (cmd, name) == ("energy", "e_normal nan") else ("refuse",)))
for cmd in ("rate", "energy", "replay"):
    extra = ["--seed", "1"] if cmd == "replay" else []
    add(f"h5:{cmd}:fifo", lambda c, cmd=cmd, extra=extra: (c.run(), c.fifo("run/energy.h5"), [cmd, c.d / "run", *extra])[2])
    add(f"h5:{cmd}:fifo as file", lambda c, cmd=cmd, extra=extra: [cmd, c.fifo("e.h5"), *extra])
    add(f"h5:{cmd}:sparse", lambda c, cmd=cmd, extra=extra: (c.run(), c.sparse("run/energy.h5"), [cmd, c.d / "run", *extra])[2])
    add(f"h5:{cmd}:/dev/zero", lambda c, cmd=cmd, extra=extra: [cmd, "/dev/zero", *extra])
    add(f"h5:{cmd}:link to fifo", lambda c, cmd=cmd, extra=extra: (c.run(), c.fifo("p.fifo"), c.link("run/energy.h5", c.d / "p.fifo"), [cmd, c.d / "run", *extra])[3])
    add(f"series:{cmd}:fifo", lambda c, cmd=cmd, extra=extra: (c.run(), c.fifo("run/series.csv"), [cmd, c.d / "run", *extra])[2],
        expect="any", writes=("run",))
    add(f"config.toml:{cmd}:fifo", lambda c, cmd=cmd, extra=extra: (c.run(), c.fifo("run/config.toml"), [cmd, c.d / "run", *extra])[2],
        expect="any", writes=("run",))

# --- 7. user-given sizes and numbers on the command line ----------------------------------
NUMBER_ARGS = [
    ("rate", ["--block-s", "1e-300"]), ("rate", ["--block-s", "-0"]), ("rate", ["--class", "-1"]),
    ("rate", ["--class", "99999999999999999999"]), ("rate", ["--xE0", "-1"]), ("rate", ["--Eb", "nan"]),
    ("rate", ["--emin", "inf"]), ("rate", ["--chi", "nan"]), ("rate", ["--x0f", "-1"]), ("rate", ["--Einf", "0"]),
    ("rate", ["--wall-share", "nan"]), ("replay", ["--seed", "99999999999999999999999", ]),
    ("replay", ["--n-times", "-5"]), ("replay", ["--class", "-1"]), ("energy", ["--size-class", "99999999999999999999"]),
]
for cmd, extra in NUMBER_ARGS:
    add(f"arg:{cmd}:{' '.join(extra)}", lambda c, cmd=cmd, extra=extra: [cmd, c.run(), *extra,
                                                                          *(["--seed", "1"] if cmd == "replay" and "--seed" not in extra else [])])
GRIND_ARGS = [["--stop-after", "-1"], ["--stop-after", "0"], ["--until", "nan"], ["--until", "2"],
              ["--cycle-fraction", "0"], ["--max-cycles", "-1"], ["--max-cycles", "10000000000"],
              ["--max-segments", "0"], ["--x-min", "-1"], ["--x-min", "nan"], ["--seed", "-1"],
              ["--energy-basis", "normal"], ["--np", "0"], ["--np", "100000"]]
for extra in GRIND_ARGS:
    add(f"arg:grind:{' '.join(extra)}", lambda c, extra=extra: ["grind", *TINY, *extra, "--out", c.d / "g"])
for extra in (["--max-steps", "0"], ["--max-steps", "-1"], ["--max-steps", "99999999999999999999999"],
              ["--settled", "/dev/zero"], ["--settled", "{fifo}"], ["--settled", "{sparse}"], ["--settled", "{missing}"],
              ["--settled", "{folder}"]):
    def _rd(c, extra=extra):
        v = extra[1]
        if v == "{fifo}":
            v = c.fifo("settled.dump")
        elif v == "{sparse}":
            v = c.sparse("settled.dump")
        elif v == "{missing}":
            v = c.d / "missing.dump"
        elif v == "{folder}":
            v = c.d
        return ["refdem", *TINY, extra[0], v, "--out", c.d / "out"]
    add(f"arg:refdem:{' '.join(extra)}", _rd)
for extra in (["--np", "0"], ["--np", "-1"], ["--np", "99999999999"]):
    for cmd in ("run", "crosscheck"):
        add(f"arg:{cmd}:{' '.join(extra)}", lambda c, cmd=cmd, extra=extra: [cmd, *TINY, *extra, "--out", c.d / "out"])
for extra in (["--cores", "0"], ["--cores", "-1"], ["--np", "0"], ["--only", "nope"], ["--only", "../x"]):
    add(f"arg:sweep:{' '.join(extra)}", lambda c, extra=extra: ["sweep", c.file("s.toml", SWEEP), *extra, "--out", c.d / "sw"])
for extra in (["--xE0", "nan"], ["--xE0", "-1"], ["--Eb", "inf"], ["--c", "soggy"], ["--c", "nan"],
              ["--gammaD", "-1"], ["--reference-lifter", "nan"], ["--reference-lifter", "-1"]):
    add(f"arg:scaleup:{' '.join(extra)}", lambda c, extra=extra: (_sweep_dir(c), ["scaleup", c.d / "sw", *extra, "--out", c.d / "up"])[1])

# --- 8. sweep files: grids, names, [cluster] ---------------------------------------------------
SWEEP_BAD = {
    "grid 100^3": '[vary]\n"balls.filling_J" = [%s]\n"rock.filling_U" = [%s]\n"mill.speed_fraction" = [%s]\n' % (
        ", ".join(f"{0.1 + i * 0.003:.4f}" for i in range(100)), ", ".join(f"{0.1 + i * 0.005:.4f}" for i in range(100)),
        ", ".join(f"{0.3 + i * 0.005:.4f}" for i in range(100))),
    "vary str": '[vary]\n"balls.filling_J" = "0.2"\n',
    "vary nested": '[vary]\n"balls.filling_J" = [[0.2]]\n',
    "vary bad key": '[vary]\n"balls" = [0.2]\n',
    "vary long key": f'[vary]\n"{LONG_KEY}" = [0.2]\n',
    "vary run": '[vary]\n"run.launcher" = ["x"]\n',
    "lifters str": 'lifters = "8"\n[vary]\n"balls.filling_J" = [0.2]\n',
    "lifters nan": 'lifters = [nan]\n[vary]\n"balls.filling_J" = [0.2]\n',
    "lifters 10000": 'lifters = [%s]\n[vary]\n"balls.filling_J" = [0.2]\n' % ", ".join(str(6 + i * 1e-3) for i in range(10000)),
    "cores str": 'cores = "2"\n[vary]\n"balls.filling_J" = [0.2]\n',
    "cores huge": 'cores = 99999999999999999999\n[vary]\n"balls.filling_J" = [0.2]\n',
    "points str": 'points = "x"\n',
    "points 5000": "points = [%s]\n" % ", ".join('{"balls.filling_J" = %g}' % (0.1 + i * 1e-5) for i in range(5000)),
    "reference str": '[vary]\n"balls.filling_J" = [0.2]\n[reference]\n"balls.filling_J" = "x"\n',
    "cluster python": '[vary]\n"balls.filling_J" = [0.2]\n[cluster]\npython = "/bin/sh -c evil"\n',
    "cluster launcher": '[vary]\n"balls.filling_J" = [0.2]\n[cluster]\nlauncher = "rm -rf ~"\n',
    "cluster sbatch output": '[vary]\n"balls.filling_J" = [0.2]\n[cluster]\nsbatch = ["--output=/root/.bashrc"]\n',
    "cluster partition inject": '[vary]\n"balls.filling_J" = [0.2]\n[cluster]\npartition = "a\\n#SBATCH --output=/root/x"\n',
    "cluster time inject": '[vary]\n"balls.filling_J" = [0.2]\n[cluster]\ntime = "1; rm -rf /"\n',
    "cluster modules path": '[vary]\n"balls.filling_J" = [0.2]\n[cluster]\nmodules = ["../../etc/x"]\n',
    "cluster modules str": '[vary]\n"balls.filling_J" = [0.2]\n[cluster]\nmodules = "openmpi"\n',
    "cluster max_parallel": '[vary]\n"balls.filling_J" = [0.2]\n[cluster]\nmax_parallel = -1\n',
    "cluster max_parallel huge": '[vary]\n"balls.filling_J" = [0.2]\n[cluster]\nmax_parallel = 99999999999999999999\n',
    "cluster str": 'cluster = "x"\n[vary]\n"balls.filling_J" = [0.2]\n',
    "analysis str": '[vary]\n"balls.filling_J" = [0.2]\n[analysis]\nxE0 = "x"\n',
    "analysis nan": '[vary]\n"balls.filling_J" = [0.2]\n[analysis]\nxE0 = [nan]\n',
    "analysis c": '[vary]\n"balls.filling_J" = [0.2]\n[analysis]\nc = [1]\n',
    "analysis ref lifter": '[vary]\n"balls.filling_J" = [0.2]\n[analysis]\nreference_lifter_mm = "x"\n',
    "base int": 'base = 3\n[vary]\n"balls.filling_J" = [0.2]\n',
    "base missing": 'base = "nope.toml"\n[vary]\n"balls.filling_J" = [0.2]\n',
    "base /dev/zero": 'base = "/dev/zero"\n[vary]\n"balls.filling_J" = [0.2]\n',
    "quick str": 'quick = "x"\n[vary]\n"balls.filling_J" = [0.2]\n',
    "name long": f'name = "{"n" * 1000}"\n[vary]\n"balls.filling_J" = [0.2]\n',
}
for name, text in SWEEP_BAD.items():
    for mode in (["--list"], ["--emit-jobs", "{jobs}"]) if name.startswith(("cluster", "name", "base")) else (["--list"],):
        body = text if text.startswith(("name", "base")) else SWEEP.split("[vary]")[0] + text
        add(f"sweep-file:{name}:{mode[0]}", lambda c, body=body, mode=mode: [
            "sweep", c.file("s.toml", body), *[str(c.d / "jobs") if m == "{jobs}" else m for m in mode],
            "--out", c.d / "sw"])


def _documented(holds: bool, what: str) -> None:
    """An API case whose documented behaviour is checked: a UserError (the probe's 'ok') if it
    holds, a return (a 'wrong-success') if not."""
    if holds:
        raise UserError(f"as documented: {what}")


def _empty_launcher(c: Ctx):
    from pygrind.engine.profile import resolve_profile
    os.environ["PYGRIND_LAUNCHER"] = ""
    return lambda: _documented(resolve_profile().launcher == "", "an empty PYGRIND_LAUNCHER runs the executable alone")


add("api:empty PYGRIND_LAUNCHER", _empty_launcher)
add("run:PYGRIND_NP huge", lambda c: (os.environ.__setitem__("PYGRIND_NP", "99999999999999999999"),
                                      ["run", *TINY, "--out", c.d / "out"])[1])
add("sweep:--launcher evil", lambda c: ["sweep", c.file("s.toml", SWEEP), "--emit-jobs", c.d / "jobs",
                                        "--launcher", "srun; rm -rf ~", "--out", c.d / "sw"])
for field, val in (("executable", '"/bin/sh; x"'), ("launcher", '"a && b"'), ("launcher", "3"),
                   ("n_ranks", '"2"'), ("n_ranks", "99999999999999999999"), ("progress", '"no"'),
                   ("extractor_core", "-1"), (LONG_KEY, "1")):
    add(f"profile-field:{field[:20]}={val}", lambda c, field=field, val=val: [
        "run", *TINY, "--profile", c.file("p.toml", f"[liggghts]\n{field} = {val}\n"), "--out", c.d / "out"])


# --- 9. the Python API, wrong types ------------------------------------------------------------
def _api(fn):
    return lambda c: (lambda: fn(c))


def _api_cases():
    import pygrind
    from pygrind import api
    from pygrind.kinetics.batch import solve_kinetics
    from pygrind.liberation.batch import solve_liberation
    calls = {
        "run(profile='fast')": lambda c: pygrind.run(MillConfig(), c.d / "out", profile="fast"),
        "run(profile=3)": lambda c: pygrind.run(MillConfig(), c.d / "out", profile=3),
        "run(condition=3)": lambda c: pygrind.run(3, c.d / "out"),
        "run(condition=dict)": lambda c: pygrind.run({"mill": {}}, c.d / "out"),
        "run(out=3)": lambda c: pygrind.run(MillConfig(), 3),
        "run(overwrite='no')": lambda c: pygrind.run(MillConfig(), c.d / "out", overwrite="no"),
        "run(force='yes')": lambda c: pygrind.run(MillConfig(), c.d / "out", force="yes"),
        "rate(material='granite')": lambda c: api.rate(c.run(), material="granite"),
        "rate(material=3)": lambda c: api.rate(c.run(), material=3),
        "rate(block_s='1')": lambda c: api.rate(c.run(), block_s="1"),
        "rate(block_s=nan)": lambda c: api.rate(c.run(), block_s=float("nan")),
        "rate(block_s=True)": lambda c: api.rate(c.run(), block_s=True),
        "rate(classes='0')": lambda c: api.rate(c.run(), classes="0"),
        "rate(classes=[1.5])": lambda c: api.rate(c.run(), classes=[1.5]),
        "rate(classes=[-1])": lambda c: api.rate(c.run(), classes=[-1]),
        "rate(source=3)": lambda c: api.rate(3),
        "rate(source=None)": lambda c: api.rate(None),
        "rate(wall_share='x')": lambda c: api.rate(c.run(), wall_share="x"),
        "rate(size_basis=1)": lambda c: api.rate(c.run(), size_basis=1),
        "rate(energy_basis='kinetic')": lambda c: api.rate(c.run(), energy_basis="kinetic"),
        "rate(bogus=1)": lambda c: api.rate(c.run(), bogus=1),
        "energy(size_class='0')": lambda c: api.energy(c.run(), size_class="0"),
        "energy(size_class=1.5)": lambda c: api.energy(c.run(), size_class=1.5),
        "energy(source=3)": lambda c: api.energy(3),
        "replay(seed='1')": lambda c: api.replay(c.run(), None, "1"),
        "replay(seed=1.5)": lambda c: api.replay(c.run(), None, 1.5),
        "replay(material='x')": lambda c: api.replay(c.run(), "x", 1),
        "replay(n_times='201')": lambda c: api.replay(c.run(), None, 1, n_times="201"),
        "replay(size_class=None)": lambda c: api.replay(c.run(), None, 1, size_class=None),
        "refdem(max_steps=1.5)": lambda c: api.refdem(MillConfig(), c.d / "out", max_steps=1.5),
        "refdem(settled=3)": lambda c: api.refdem(MillConfig(), c.d / "out", max_steps=1, settled=3),
        "refdem(progress='x')": lambda c: api.refdem(MillConfig(), c.d / "out", max_steps=1, progress="x"),
        "grind(settings='x')": lambda c: api.grind(MillConfig(), c.d / "g", settings="x"),
        "grind(stop_after='1')": lambda c: api.grind(MillConfig(), c.d / "g", stop_after="1"),
        "grind(stop_after=-1)": lambda c: api.grind(MillConfig(), c.d / "g", stop_after=-1),
        "grind(profile='fast')": lambda c: api.grind(MillConfig(), c.d / "g", profile="fast"),
        "open_grind(3)": lambda c: api.open_grind(3),
        "open_grind(missing)": lambda c: api.open_grind(c.d / "nope"),
        "crosscheck(overrides='a')": lambda c: api.crosscheck(None, "a", c.d / "x"),
        "crosscheck(condition=3)": lambda c: api.crosscheck(3, None, c.d / "x"),
        "crosscheck(profile='x')": lambda c: api.crosscheck(None, None, c.d / "x", profile="x"),
        "crosscheck_from(3)": lambda c: api.crosscheck_from(3),
        "run_sweep(3)": lambda c: api.run_sweep(3, c.d / "sw"),
        "run_sweep(cores='2')": lambda c: api.run_sweep(c.file("s.toml", SWEEP), c.d / "sw", cores="2"),
        "scale_up(3)": lambda c: api.scale_up(3),
        "scale_up(xE0='x')": lambda c: (_sweep_dir(c), api.scale_up(c.d / "sw", xE0="x"))[1],
        "scale_up(Eb=[nan])": lambda c: (_sweep_dir(c), api.scale_up(c.d / "sw", Eb=[float("nan")]))[1],
        "solve_kinetics(3)": lambda c: solve_kinetics(3),
        "solve_kinetics(dict)": lambda c: solve_kinetics({"sizes": {}}),
        "solve_liberation(target='x')": lambda c: solve_liberation(LFILE, "x"),
        "solve_liberation(target=2)": lambda c: solve_liberation(LFILE, 2.0),
        "kinetics.save(folder=3)": lambda c: solve_kinetics(KFILE).save(3, figures=False),
        "RunFolder(3)": lambda c: api.RunFolder(3),
        "RunFolder(None)": lambda c: api.RunFolder(None),
        "Material(gamma_D='2')": lambda c: pygrind.Material(gamma_D="2"),
        "Material(xE0_Jmm_per_kg=nan)": lambda c: pygrind.Material(xE0_Jmm_per_kg=float("nan")),
        "Material(strength='x')": lambda c: pygrind.Material(strength="x"),
        "MillConfig.replace(mill=3)": lambda c: MillConfig().replace(mill=3),
        "MillConfig.replace(mill={'diameter_mm': '200'})": lambda c: MillConfig().replace(mill={"diameter_mm": "200"}),
        "MillConfig.replace(nope={})": lambda c: MillConfig().replace(nope={}),
        "load_config(3)": lambda c: pygrind.load_config(3),
        "load_config(overrides='a=b')": lambda c: pygrind.load_config(None, "mill.diameter_mm=3"),
    }
    return calls


def _safe_api_cases():
    try:
        return _api_cases()
    except Exception as e:            # an import failure is itself a finding
        err = e
        return {f"api import ({type(err).__name__})": lambda c: (_ for _ in ()).throw(err)}


for name, fn in _safe_api_cases().items():
    add(f"api:{name}", lambda c, fn=fn: (lambda: fn(c)))


# ----------------------------------------------------------------------------- running a case
def _child(target, wfd: int) -> None:
    """In a forked child: run the case with bounded memory, its output captured; send the answer
    (rc, or the exception's type, whether it is pygrind's and its message) as JSON; exit."""
    resource.setrlimit(resource.RLIMIT_AS, (MEM_LIMIT, MEM_LIMIT))
    out, err = io.StringIO(), io.StringIO()
    sys.stdout, sys.stderr = out, err
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.dup2(null, 2)
    res: dict = {}
    try:
        if callable(target):
            target()
            res["rc"] = 0
        else:
            res["rc"] = main([str(a) for a in target])
    except SystemExit as e:
        res["rc"] = e.code if isinstance(e.code, int) else 2
    except BaseException as e:          # noqa: BLE001 - the probe sorts it
        msg = str(e)
        res["exc"] = {"type": type(e).__name__, "user": isinstance(e, UserError), "lines": msg.count("\n") + 1,
                      "len": len(msg), "msg": msg[:300]}
    res["out"], res["err"] = out.getvalue()[-4000:], err.getvalue()[-20000:]
    try:
        data = json.dumps(res).encode()
        with os.fdopen(wfd, "wb") as f:
            f.write(data)
    finally:
        os._exit(0)


def _invoke(target) -> tuple[str, dict]:
    """Run an argv (pygrind.cli.main) or an API call in a forked child; ('hang', {}) if it gives no
    answer within HANG_S (it is then killed), else ('done', the child's answer)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        _child(target, w)
    os.close(w)
    chunks, t_end = [], time.monotonic() + HANG_S
    with os.fdopen(r, "rb") as f:
        while True:
            left = t_end - time.monotonic()
            ready = select.select([f], [], [], max(left, 0))[0] if left > 0 else []
            if not ready:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                return "hang", {}
            b = os.read(f.fileno(), 1 << 20)
            if not b:
                break
            chunks.append(b)
    os.waitpid(pid, 0)
    data = b"".join(chunks)
    return ("done", json.loads(data)) if data else ("crash", {})


def _message_ok(err: str) -> bool:
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(("usage:", "       "))
             and "warning" not in ln]
    errs = [ln for ln in lines if "error" in ln]
    return len(errs) == 1 and len(errs[0]) <= MAX_MESSAGE and len(lines) == len(errs)


def classify(c: Ctx, cs: Case, capsys, marker: Path) -> tuple[str, str]:
    """The outcome of one case and a line saying why."""
    c.outside.mkdir(parents=True, exist_ok=True)
    c.sentinel.write_bytes(SENTINEL)
    target = cs.setup(c)
    before = tree_state(c.d)
    how, res = _invoke(target)
    if how == "hang":
        return "hang", f"no answer in {HANG_S:g} s (or memory beyond {MEM_LIMIT >> 30} GB)"
    if how == "crash":
        return "traceback", "the child died without an answer"
    rc, exc, out, err = res.get("rc"), res.get("exc"), res["out"], res["err"]
    after = tree_state(c.d)
    started = marker.exists()
    marker.unlink(missing_ok=True)
    if c.sentinel.read_bytes() != SENTINEL or tree_state(c.outside) != {k[len("outside/"):]: v for k, v in before.items()
                                                                     if k.startswith("outside/")}:
        return "write-outside", "a link target outside was written"
    lost = [k for k in before if k not in after and not any(k.startswith(w + "/") or k == w for w in cs.writes)]
    if lost:
        return "loss", f"lost {lost[:3]}" + (" (and the engine was started)" if started else "")
    if started:
        return "engine-started", "LIGGGHTS (the stand-in) was started"
    if exc is not None:
        if exc["user"] and cs.name.startswith("api:"):
            if exc["lines"] > 1 or exc["len"] > MAX_MESSAGE:
                return "message", f"{exc['type']} of {exc['len']} chars / {exc['lines']} lines"
            return "ok", exc["msg"][:120]
        return "traceback", f"{exc['type']}: {exc['msg'][:200]}"
    if "Traceback" in err:
        return "traceback", err.strip().splitlines()[-1][:200]
    changed = [k for k in after if after.get(k) != before.get(k) and not any(k == w or k.startswith(w + "/") for w in cs.writes)]
    expect = cs.expect
    if expect == "succeed":
        if rc != 0:
            return "wrong-refusal", f"rc {rc}: {err.strip()[:200]}"
        return "ok", "succeeded"
    if rc == 0:
        if expect in ("any", "refuse-or-note") and not changed:
            return "ok", "succeeded, wrote nothing unexpected"
        if expect == "any":
            return "ok", "succeeded"
        return "wrong-success", f"exit 0: {out.strip()[:160]!r}"
    if rc != 2:
        return "wrong-code", f"exit {rc}: {err.strip()[:200]}"
    if changed:
        return "write", f"refused but changed {changed[:3]}"
    if not _message_ok(err):
        return "message", f"{len(err)} chars, {err.count(chr(10))} lines: {err[:160]!r}"
    return "ok", err.strip()[:160]


@pytest.fixture(scope="module", autouse=True)
def _report():
    yield
    if OUTCOMES:
        print("\nhostile-input probe: " + ", ".join(f"{k} {v}" for k, v in OUTCOMES.most_common())
              + f" ({sum(OUTCOMES.values())} cases)", file=sys.__stderr__)


@pytest.fixture
def engine_stand_in(tmp_path_factory, monkeypatch) -> Path:
    """PYGRIND_LIGGGHTS: a program that leaves a marker, so that a case starting the engine shows."""
    d = tmp_path_factory.mktemp("engine")
    marker = d / "started"
    exe = d / "liggghts"
    exe.write_text(f"#!/bin/sh\ntouch {marker}\nexit 1\n")
    exe.chmod(0o755)
    monkeypatch.setenv("PYGRIND_LIGGGHTS", str(exe))
    monkeypatch.setenv("PYGRIND_LAUNCHER", "")
    monkeypatch.delenv("PYGRIND_LAUNCHER")
    return marker


@pytest.mark.parametrize("cs", CASES, ids=[c.name[:90] for c in CASES])
def test_hostile_input(cs: Case, tmp_path, template, capsys, monkeypatch, engine_stand_in):
    monkeypatch.chdir(tmp_path)
    os.environ.pop("PYGRIND_LAUNCHER", None)
    os.environ.pop("PYGRIND_NP", None)
    ctx = Ctx(tmp_path / "case", template)
    ctx.d.mkdir()
    cwd_before = sorted(os.listdir(tmp_path))
    outcome, why = classify(ctx, cs, capsys, engine_stand_in)
    os.environ.pop("PYGRIND_LAUNCHER", None)
    os.environ.pop("PYGRIND_NP", None)
    if outcome == "ok" and sorted(os.listdir(tmp_path)) != cwd_before:
        outcome, why = "write-outside", f"wrote into the current folder: {sorted(os.listdir(tmp_path))}"
    OUTCOMES[outcome] += 1
    if os.environ.get("HOSTILE_LOG"):
        with open(os.environ["HOSTILE_LOG"], "a") as f:
            f.write(json.dumps({"case": cs.name[:120], "outcome": outcome, "why": why[:300]}) + "\n")
    assert outcome == "ok", f"{outcome}: {why}"
