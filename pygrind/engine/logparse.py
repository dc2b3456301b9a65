"""Pure parsers for LIGGGHTS screen/log text (no engine needed): thermo tables, errors, version."""
from __future__ import annotations

import re
from pathlib import Path

import pandas as pd

_VERSION_RE = re.compile(r"LIGGGHTS \(Version ([^)]*)\)")


def liggghts_version(text: str) -> str | None:
    m = _VERSION_RE.search(text)
    return m.group(1).strip() if m else None


def find_error(text: str) -> str | None:
    """The first 'ERROR...' line LIGGGHTS printed (ERROR or ERROR on proc N), or None."""
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("ERROR"):
            return s
    return None


_INSERTED = re.compile(r"Particle insertion ins(\d+): inserted (\d+) particle templates")


def inserted_per_fix(text: str) -> dict[int, int]:
    """{K: particles placed by `fix insK ... insert/pack`} from a settle log (LIGGGHTS INFO lines)."""
    out: dict[int, int] = {}
    for k, n in _INSERTED.findall(text):
        out[int(k)] = out.get(int(k), 0) + int(n)
    return out


def is_thermo_header(line: str) -> bool:
    return line.split()[:1] == ["Step"]


def parse_thermo(text: str) -> pd.DataFrame:
    """All thermo blocks of a log as one DataFrame (columns as in the header; 'Step' int).

    A block starts at a header line 'Step ...' and ends at the first line that is not a row of
    numbers of the header's width (e.g. 'Loop time of ...'). A truncated last line is dropped.
    """
    frames = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        if is_thermo_header(lines[i]):
            cols = lines[i].split()
            rows = []
            i += 1
            while i < len(lines):
                parts = lines[i].split()
                if len(parts) != len(cols):
                    break
                try:
                    rows.append([float(p) for p in parts])
                except ValueError:
                    break
                i += 1
            if rows:
                df = pd.DataFrame(rows, columns=cols)
                df["Step"] = df["Step"].astype("int64")
                frames.append(df)
        else:
            i += 1
    if not frames:
        return pd.DataFrame()
    out = pd.concat(frames, ignore_index=True)
    return out.drop_duplicates(subset="Step", keep="last").reset_index(drop=True)


def parse_thermo_file(path: str | Path) -> pd.DataFrame:
    return parse_thermo(Path(path).read_text(errors="replace"))
