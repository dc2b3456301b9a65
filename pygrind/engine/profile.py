"""Machine settings of the LIGGGHTS engine: which executable, how it is launched, on how many ranks.

A :class:`LiggghtsProfile` is not part of the operating condition (:class:`pygrind.config.MillConfig`).
A condition describes physics and is meant to be shared; a profile describes the machine it runs on
and comes only from the user's own profile file, the environment or the command line. pygrind never
executes a program named in a condition file: that is the security boundary between the two.

Resolution (:func:`resolve_profile`, later wins):

1. the defaults of :class:`LiggghtsProfile`,
2. the profile file, section ``[liggghts]``: ``$PYGRIND_PROFILE`` if set (it must exist), else
   ``$XDG_CONFIG_HOME/pygrind/profile.toml`` (default ``~/.config/pygrind/profile.toml``) if it exists,
3. the environment: ``PYGRIND_LIGGGHTS`` (executable), ``PYGRIND_LAUNCHER``, ``PYGRIND_NP`` (ranks),
4. explicit overrides (the CLI's ``--np``, ``--no-progress``; ``None`` means "not given").

Profile file::

    [liggghts]
    executable = "liggghts"                       # name on PATH or a path; extra tokens are arguments
    launcher = "mpirun --allow-run-as-root -np {n}"   # {n} = rank count; "" runs the executable alone
    n_ranks = 2
    extractor_core = true                         # rotate stage on n_ranks - 1 ranks while extracting
    progress = true                               # progress bars on stderr
"""
from __future__ import annotations

import dataclasses
import os
import re
from dataclasses import dataclass, fields
from pathlib import Path

from ..config import ConfigError, read_toml

#: characters allowed in a token of the executable or the launcher (no shell syntax, no quotes)
SAFE_TOKEN_RE = re.compile(r"^[A-Za-z0-9_./{}\-=:+,@%]+\Z")
MAX_RANKS = 4096
PROFILE_ENV = "PYGRIND_PROFILE"
#: environment variable -> profile field
ENV_FIELDS = {"PYGRIND_LIGGGHTS": "executable", "PYGRIND_LAUNCHER": "launcher", "PYGRIND_NP": "n_ranks"}
SECTION = "liggghts"


class ProfileError(ConfigError):
    """A LIGGGHTS profile value is unknown, of the wrong type or out of range (names its source)."""


def _check_tokens(where: str, name: str, value) -> str:
    if not isinstance(value, str):
        raise ProfileError(f"{where}: {name} = {value!r}: expected a string")
    for tok in value.split():
        if not SAFE_TOKEN_RE.match(tok):
            raise ProfileError(f"{where}: {name} = {value!r}: token {tok!r} has characters outside "
                               f"[A-Za-z0-9_./{{}}-=:+,@%]")
    return value


def check_field(where: str, name: str, value):
    """Validate one profile field; raise a one-line ProfileError naming `where` and the field."""
    if name == "executable":
        if not _check_tokens(where, name, value).strip():
            raise ProfileError(f"{where}: executable is empty; allowed: an executable name or path")
    elif name == "launcher":
        if "{n}" not in _check_tokens(where, name, value) and value.strip():
            raise ProfileError(f"{where}: launcher = {value!r} must contain '{{n}}' for the rank count "
                               f"(e.g. 'mpirun -np {{n}}', 'srun -n {{n}}'), or be empty")
    elif name == "n_ranks":
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_RANKS:
            raise ProfileError(f"{where}: n_ranks = {value!r}: expected an integer in [1, {MAX_RANKS}]")
    elif name in ("extractor_core", "progress"):
        if not isinstance(value, bool):
            raise ProfileError(f"{where}: {name} = {value!r}: expected true or false")
    else:
        raise ProfileError(f"{where}: unknown key {name!r}; allowed: {', '.join(FIELD_NAMES)}")
    return value


@dataclass(frozen=True)
class LiggghtsProfile:
    """How this machine runs LIGGGHTS: executable, launcher prefix ({n} = ranks), rank count, whether
    the rotate stage leaves a core to the energy extractor, and whether progress bars are shown."""
    executable: str = "liggghts"
    launcher: str = "mpirun --allow-run-as-root -np {n}"
    n_ranks: int = 2
    extractor_core: bool = True
    progress: bool = True

    def __post_init__(self):
        for f in fields(self):
            check_field("LiggghtsProfile", f.name, getattr(self, f.name))

    def command(self, deck_name: str, log_name: str, n_ranks: int | None = None, *,
                serial: bool = False) -> list[str]:
        """argv: launcher prefix ({n} = n_ranks, default self.n_ranks) + executable -in DECK -log LOG.
        serial=True: the executable alone (one rank, no launcher)."""
        n = self.n_ranks if n_ranks is None else check_field("command", "n_ranks", n_ranks)
        prefix = [] if serial else self.launcher.replace("{n}", str(n)).split()
        if not prefix and n != 1 and not serial:
            raise ProfileError(f"launcher is empty (the executable runs alone): only 1 rank possible, "
                               f"asked for {n}; set a launcher such as 'mpirun -np {{n}}'")
        return prefix + self.executable.split() + ["-in", deck_name, "-log", log_name]

    def with_(self, **changes) -> "LiggghtsProfile":
        """A copy with fields changed (None values are ignored), validated."""
        for k in changes:
            if k not in FIELD_NAMES:
                raise ProfileError(f"unknown profile field {k!r}; allowed: {', '.join(FIELD_NAMES)}")
        return dataclasses.replace(self, **{k: v for k, v in changes.items() if v is not None})

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_toml(self) -> str:
        """The profile as a complete profile file (section [liggghts])."""
        def val(v):
            return ("true" if v else "false") if isinstance(v, bool) else f'"{v}"' if isinstance(v, str) else str(v)
        return f"[{SECTION}]\n" + "".join(f"{k} = {val(v)}\n" for k, v in self.to_dict().items())


FIELD_NAMES = tuple(f.name for f in fields(LiggghtsProfile))


def default_profile_path() -> Path:
    """$XDG_CONFIG_HOME/pygrind/profile.toml, or ~/.config/pygrind/profile.toml."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "pygrind" / "profile.toml"


def _profile_file(path: str | Path | None) -> tuple[Path | None, str]:
    """(file to read or None, how it was chosen); an explicitly named file must exist."""
    if path is not None:
        p, how = Path(path), "--profile"
    elif os.environ.get(PROFILE_ENV):
        p, how = Path(os.environ[PROFILE_ENV]), PROFILE_ENV
    else:
        p = default_profile_path()
        return (p if p.is_file() else None), "default location"
    if not p.is_file():
        raise ProfileError(f"profile file {p} ({how}) does not exist")
    return p, how


def read_profile_file(path: str | Path) -> dict:
    """The [liggghts] values of a profile file, each validated (errors name the file and key)."""
    p = Path(path)
    data = read_toml(p, "profile file", ProfileError)
    extra = set(data) - {SECTION}
    if extra:
        raise ProfileError(f"profile file {p}: unknown section or key {', '.join(sorted(extra))}; "
                           f"allowed: [{SECTION}]")
    sec = data.get(SECTION, {})
    if not isinstance(sec, dict):
        raise ProfileError(f"profile file {p}: [{SECTION}] must be a table")
    where = f"profile file {p} [{SECTION}]"
    return {k: check_field(where, k, v) for k, v in sec.items()}


def _env_values() -> dict:
    out = {}
    for var, name in ENV_FIELDS.items():
        raw = os.environ.get(var)
        if raw is None or raw == "" and name != "launcher":     # an empty launcher: the executable alone
            continue
        value: object = raw
        if name == "n_ranks":
            try:
                value = int(raw.strip())
            except ValueError:
                raise ProfileError(f"environment {var} = {raw!r}: expected an integer in [1, {MAX_RANKS}]") from None
        out[name] = check_field(f"environment {var}", name, value)
    return out


def resolve_profile(path: str | Path | None = None, **overrides) -> LiggghtsProfile:
    """defaults < profile file < environment < overrides (None values ignored); see the module doc."""
    values: dict = {}
    p, _ = _profile_file(path)
    if p is not None:
        values.update(read_profile_file(p))
    values.update(_env_values())
    for k, v in overrides.items():
        if v is not None:
            values[k] = check_field("override", k, v)
    return LiggghtsProfile(**values)
