"""Command-line plumbing shared by the recipes: one-line errors, no tracebacks."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

CONFIG_DIR = Path(__file__).resolve().parent / "config"
GROUPS = ("env", "algo", "prior")


def fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def check_group_choices(argv: Sequence[str]) -> None:
    """Rejects an unknown ``env=`` / ``algo=`` / ``prior=`` before hydra composes (its message spans lines)."""
    for arg in argv:
        key, sep, value = arg.lstrip("+~").partition("=")
        if sep and key in GROUPS:
            choices = sorted(p.stem for p in (CONFIG_DIR / key).glob("*.yaml"))
            if key == "prior":
                choices = [c for c in choices if c not in ("nav", "panda")] + ["nav", "panda"]
            if value not in choices:
                fail(f"{key}: unknown value {value!r}; choose one of {choices}")


@contextlib.contextmanager
def one_line_errors() -> Iterator[None]:
    """Turns the package's deliberate errors into a one-line message and exit status 2."""
    from bcf_trl.exceptions import BCFError

    try:
        yield
    except BCFError as err:
        fail(str(err))
