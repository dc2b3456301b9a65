"""Collision-energy extraction of a run whose deck took an explicit population (pygrind.grind).

    python -m pygrind.grind.extract RUN_DIR

Same as ``python -m pygrind.energy.extract RUN_DIR`` except that the contact-law table (kn, C_n,
kt, C_t per atom-type pair) is derived from RUN_DIR/population.json (one atom type per size class
of the regenerated charge) instead of the config's feed split. The energy extractor looks the law
up through its module-level ``derive``; this entry point binds the population to it, in this
subprocess only, and then runs the unchanged extractor.
"""
from __future__ import annotations

import functools
import sys
from pathlib import Path

from ..derived import derive
from ..engine.runner import load_population


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if len(argv) != 1:
        print("usage: python -m pygrind.grind.extract RUN_DIR", file=sys.stderr)
        return 2
    from ..energy import extract as ex
    pop = load_population(Path(argv[0]))
    if pop is not None:
        ex.derive = functools.partial(derive, population=pop)
    return ex.main(argv)


if __name__ == "__main__":
    sys.exit(main())
