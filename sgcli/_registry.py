"""What the three registries share: the keyword options of a builder, and their check.

``SEGMENTATORS``, ``EMBEDDERS`` and ``DATASETS`` map a name to a builder (a
function, or a reader class). A builder's *options* are its parameters that
have a default (``dataset`` and ``root`` have none); no builder takes
``**kwargs``, so its signature is the whole list, and reading it needs no
import of the backend (``sgcli --help`` stays free of torch).

Two rules, applied by each registry's front door (``build_segmentator``,
``build_embedder``, ``open_dataset``) through :func:`select_options`:

- a name that no builder of the registry takes is refused with a one-line
  :class:`~sgcli.errors.ConfigError` that names the backend, the unknown
  option(s) and the options the backend takes;
- an option that another backend of the registry takes is dropped: the CLI
  hands one set of options to whichever backend is chosen (SAM's grid
  settings reach ``classic`` too, ``--camera`` reaches ``ocid``).

The builder functions, as ``SEGMENTATORS`` and ``EMBEDDERS`` hold them,
refuse every option they do not take (:func:`checked_builders`), so a direct
call fails the same way; ``DATASETS`` holds the reader classes themselves.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Iterable, Mapping

from sgcli.errors import ConfigError

_KEYWORD = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)


@functools.cache
def option_names(builder: Callable) -> tuple[str, ...]:
    """The keyword options ``builder`` takes: its parameters with a default, in order.

    Raises:
        TypeError: ``builder`` takes ``**kwargs`` (its options could not be checked).
    """
    parameters = inspect.signature(builder).parameters.values()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        raise TypeError(
            f"{builder.__qualname__} takes **kwargs: name each option it takes in its signature"
        )
    return tuple(p.name for p in parameters if p.kind in _KEYWORD and p.default is not p.empty)


def unknown_options_error(
    kind: str, name: str, unknown: Iterable[str], accepted: Iterable[str]
) -> ConfigError:
    """``segmentator classic: unknown option 'min_aera'; it takes: device``."""
    unknown, accepted = list(unknown), list(accepted)
    plural = "s" if len(unknown) > 1 else ""
    takes = f"it takes: {', '.join(accepted)}" if accepted else "it takes none"
    return ConfigError(
        f"{kind} {name}: unknown option{plural} {', '.join(map(repr, unknown))}; {takes}"
    )


def refuse_unknown(kind: str, name: str, accepted: Iterable[str], options: Iterable[str]) -> None:
    """Raise :func:`unknown_options_error` for the ``options`` not in ``accepted``."""
    accepted = tuple(accepted)
    unknown = [k for k in options if k not in accepted]
    if unknown:
        raise unknown_options_error(kind, name, unknown, accepted)


def select_options(
    kind: str, name: str, registry: Mapping[str, Callable], options: Mapping[str, object]
) -> dict[str, object]:
    """The ``options`` that backend ``name`` takes, the others' dropped, unknown names refused.

    Args:
        kind: what the registry holds, for the message (``segmentator``, ``embedder``, ``dataset``).
        name: the chosen backend, a key of ``registry``.
        registry: name -> builder.
        options: keyword options as the caller gives them.

    Raises:
        ConfigError: an option that no backend of ``registry`` takes.
    """
    own = option_names(registry[name])
    others = {o for n, b in registry.items() if n != name for o in option_names(b)}
    refuse_unknown(kind, name, own, [k for k in options if k not in others])
    return {k: v for k, v in options.items() if k in own}


def checked_builders(kind: str, builders: Mapping[str, Callable]) -> dict[str, Callable]:
    """``builders`` with each one refusing, by ConfigError, a keyword it does not take."""
    return {name: _checked(kind, name, builder) for name, builder in builders.items()}


def _checked(kind: str, name: str, builder: Callable) -> Callable:
    accepted = option_names(builder)

    @functools.wraps(builder)
    def build(*args, **options):
        refuse_unknown(kind, name, accepted, options)
        return builder(*args, **options)

    return build
