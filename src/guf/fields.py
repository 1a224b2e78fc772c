"""What every TOML-backed pydantic schema of guf shares (experiment configs, world files, learning tasks): the
finite-float field types, and the coercion of TOML's integers where a float is declared (TOML writes 5 for 5.0;
pydantic's strict mode would keep an int)."""

from __future__ import annotations

from typing import Annotated, get_args, get_origin

from pydantic import Field

#: a float that is not NaN or infinite
Finite = Annotated[float, Field(allow_inf_nan=False)]
#: three finite floats (a vector)
Vec3 = tuple[Finite, Finite, Finite]


def is_float(annotation) -> bool:
    """True if a field's annotation is a float (plain or Annotated)."""
    return annotation is float or (get_origin(annotation) is Annotated and get_args(annotation)[0] is float)


def as_float(v):
    """An int (not a bool) as a float; anything else, and an int beyond any float, unchanged (the field's own
    check then names it)."""
    if isinstance(v, int) and not isinstance(v, bool):
        try:
            return float(v)
        except OverflowError:
            return v
    return v


def where(loc) -> str:
    """A pydantic error's location as a dotted path (``reference.speed_m_s``; "(top level)" for none)."""
    return ".".join(str(p) for p in loc) or "(top level)"


def validation_message(e) -> str:
    """Every error of a pydantic ValidationError on one line: ``dotted.path: message (got value)``, joined by
    "; " (an unknown key says so; a value longer than 80 characters is cut)."""
    lines = []
    for err in e.errors():
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        msg = msg.removeprefix("Value error, ")
        got = repr(err.get("input"))
        got = got if len(got) <= 80 else got[:60] + f"... ({len(got)} characters)"
        lines.append(f"{where(err['loc'])}: {msg}" + (f" (got {got})" if err["type"] != "extra_forbidden"
                                                      and not isinstance(err.get("input"), dict) else ""))
    return "; ".join(lines)


def validate_as(model, data, source: str, what: str, error: type, message=validation_message):
    """``model.model_validate(data)`` (a pydantic model of sections), or ``error`` on one line naming ``source``:
    not a table, every bad field (``message(ValidationError)``: :func:`validation_message` by default), or
    nested too deeply to be a ``what``. Experiment configs, world files and learning tasks are validated by it."""
    from pydantic import ValidationError

    if not isinstance(data, dict):
        raise error(f"{source}: a {what} is a table of sections, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as e:
        raise error(f"{source}: {message(e)}") from None
    except RecursionError:
        raise error(f"{source}: not a {what}: nested too deeply") from None
