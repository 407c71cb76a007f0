"""Keyword options passed through a convenience function to a solver: unknown ones are named."""

from __future__ import annotations

import contextlib
import inspect
from collections.abc import Iterator, Sequence
from typing import Any


def check_options(
    target: Any, options: dict[str, Any], caller: str, own: Sequence[str] = ()
) -> None:
    """ValueError naming the unknown keyword ``options`` of ``caller`` (which passes them on
    to ``target``, a class or function), with the keywords it accepts: ``caller``'s ``own``
    ones, then ``target``'s."""
    params = inspect.signature(target).parameters
    accepted = [*own, *(p for p in params if p not in ("self", "problem", "zeta"))]
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise ValueError(f"{caller}: unknown option(s) {unknown}; expected among {accepted}")


@contextlib.contextmanager
def options_named_on_build_error(what: str, name: str, options: Any) -> Iterator[None]:
    """Turn a CasADi RuntimeError raised while building ``what`` (e.g. an option the solver
    does not know) into a ValueError naming the ``name=options`` the user passed. A
    NotImplementedError (a RuntimeError too: the project's own refusal of a combination, e.g.
    tilt='dynamic' offline) passes unchanged, since those options did not cause it."""
    try:
        yield
    except NotImplementedError:
        raise
    except RuntimeError as err:
        raise ValueError(
            f"cannot build the {what} with {name}={options!r}: {' '.join(str(err).split())[:300]}"
        ) from None
