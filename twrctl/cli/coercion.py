"""typer's coercion of a command's parameters, built when a parameter gets a value.

typer (0.2x) coerces every parameter through a pydantic ``TypeAdapter`` that it builds
when the parameter's value is processed, also for a parameter the command line leaves
at ``None``, whose coercion is ``None`` (or ``()``) without one. The first adapter
loads pydantic's schema machinery: for a completion, a ``--help`` or a command whose
options are mostly left out, that is most of what the parsing costs.
:func:`defer_coercion` gives each parameter a stand-in that builds typer's own coercion
on the first value that is not ``None`` and hands it over (same checks, same
messages). With a typer that has no such layer, or one of another shape (a newer typer
whose ``RuntimeParam`` takes other fields, a parameter without ``type_descriptor``), it
does nothing: typer then builds its coercions itself, as it always does
(``tests/test_examples.py`` runs commands so).
"""
from __future__ import annotations

from dataclasses import dataclass

try:
    from typer._coercion import RuntimeParam, build_runtime_param
except ImportError:  # pragma: no cover - a typer without the coercion layer
    RuntimeParam = build_runtime_param = None


def defer_coercion(params) -> None:
    """Give each of these click parameters of typer's a coercion built on first use."""
    global Deferred
    if Deferred is None:
        return
    for param in params:
        if getattr(param, "_runtime_param", False) is None:  # typer's, not built yet
            try:
                desc = param.type_descriptor
                deferred = Deferred(annotation=desc.annotation,
                                    parameter_info=desc.parameter_info, descriptor=desc)
            except (AttributeError, TypeError):  # typer's internals moved: leave them be
                Deferred = None
                return
            param._runtime_param = deferred


if RuntimeParam is not None:
    @dataclass(frozen=True)
    class Deferred(RuntimeParam):
        """typer's coercion, built on the first value that is not ``None`` (typer's
        ``RuntimeParam.coerce`` answers ``None`` itself, without ``_coerce_value``)."""

        descriptor: object = None

        def _coerce_value(self, value, param, ctx):
            real = param._runtime_param = build_runtime_param(self.descriptor)
            return real._coerce_value(value, param=param, ctx=ctx)
else:  # pragma: no cover
    Deferred = None
