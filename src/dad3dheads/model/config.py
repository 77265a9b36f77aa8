"""The network's configuration (the ``model`` section of an experiment config), and the
typed settings every config section is made of.

Training reads it from the YAML file (:mod:`dad3dheads.train.config`); a checkpoint
carries it, and :mod:`dad3dheads.model.checkpoint` rebuilds the network from it
(:func:`model_config_from_dict`). The defaults are the shipped network's
(``inference/data/mobile_real.pt``, the default model).

Every section is a frozen pydantic model (:class:`Settings`) that reads each value by
its field's type: a boolean is true/false, yes/no or 1/0; a number must parse (and be
finite), a boolean is not one; an optional field also takes null / none / ~; a string
field keeps a number's text (``precision: 16``). Ranges and choices are part of the
fields. :func:`validation_messages` turns pydantic's ``ValidationError`` into lines that
name the dotted key, what it must be and the value given.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

from ..errors import InputError

__all__ = [
    "Bool",
    "Float",
    "Int",
    "MaybeFloat",
    "MaybeInt",
    "MaybeStr",
    "ModelConfig",
    "Settings",
    "model_config_from_dict",
    "validation_messages",
]

#: the words that stand for ``None`` in a field that may be null, and those that stand
#: for true / false in a boolean field (case-insensitive)
_NULL_WORDS = frozenset({"", "null", "none", "~"})
_TRUE_WORDS = frozenset({"true", "yes", "1"})
_FALSE_WORDS = frozenset({"false", "no", "0"})


def _bool(value: Any) -> Any:
    if isinstance(value, bool):
        return value
    word = str(value).strip().lower() if isinstance(value, str | int) else None
    if word in _TRUE_WORDS:
        return True
    if word in _FALSE_WORDS:
        return False
    raise ValueError("not a boolean")


def _not_bool(value: Any) -> Any:
    """A boolean is not a number here (``batch_size: true`` is a mistake, not 1)."""
    if isinstance(value, bool):
        raise ValueError("a boolean is not a number")
    return value


def _nullable(value: Any) -> Any:
    if isinstance(value, str) and value.strip().lower() in _NULL_WORDS:
        return None
    return value


Bool = Annotated[bool, BeforeValidator(_bool)]
Int = Annotated[int, BeforeValidator(_not_bool)]
Float = Annotated[float, BeforeValidator(_not_bool)]
MaybeInt = Annotated[int | None, BeforeValidator(_not_bool), BeforeValidator(_nullable)]
MaybeFloat = Annotated[float | None, BeforeValidator(_not_bool), BeforeValidator(_nullable)]
MaybeStr = Annotated[str | None, BeforeValidator(_nullable)]


class Settings(BaseModel):
    """A config section: frozen, unknown keys refused, each value read by its type."""

    model_config = ConfigDict(
        frozen=True, extra="forbid", allow_inf_nan=False, coerce_numbers_to_str=True
    )


class ModelConfig(Settings):
    encoder: str = "mobilenetv2_100"
    image_size: Annotated[Int, Field(ge=32, multiple_of=32)] = 128
    feature_size: Annotated[Int, Field(ge=1)] = 64
    bifpn_blocks: Annotated[Int, Field(ge=0)] = 1
    head_model: str = "open"
    assets: MaybeStr = None
    # the head model's identity / expression components the network predicts; None: all
    # of them (the open model's 120 / 52, FLAME 2020's 300 / 100)
    num_shape: MaybeInt = Field(default=None, ge=0)
    num_expression: MaybeInt = Field(default=None, ge=0)
    pretrained: str = "none"  # "imagenet" (mobilenetv2_100), or a state dict path
    # "camera": the network's rotation is the camera-frame rotation (the paper);
    # "view": it is relative to the viewing ray, plus a focal-length head, and
    # R_camera = R_ray @ R_view (geometry/view.py)
    rotation_frame: Literal["camera", "view"] = "view"
    # initial heatmap probability (None: default init, 0.5 everywhere)
    heatmap_prior: MaybeFloat = Field(default=0.01, gt=0, lt=1)
    # before each regression head's last linear layer (the release's: 0.3)
    head_dropout: Annotated[Float, Field(ge=0, lt=1)] = 0.0
    # 1: the heads see the last stage's mean over the crop (the release); g > 1: a
    # 1x1 conv to 64 channels, then the mean over each cell of a g x g grid, flattened
    pool_grid: Annotated[Int, Field(ge=1)] = 4
    # true: the 6D rotation comes from a regression head of its own instead of the
    # shared parameter head (model/dad3dnet.py)
    rotation_head: Bool = True
    # a dad3d checkpoint (a dad3d train checkpoint or a slim export such as the
    # shipped model) whose network weights, its moving average when it kept one,
    # start this run instead of model.pretrained; the optimiser, schedule and
    # clock start fresh, and the network must be the same (fine-tuning)
    init_from: MaybeStr = None
    # true: the network's shape / expression / jaw outputs are clamped into the head
    # model's valid ranges (headmodel/bounds.py), so no image makes a head the model
    # was not meant to make; loss.bounds keeps the raw outputs near the range
    bound_coefficients: Bool = True


# ------------------------------------------------------------------ error messages
_KINDS = {int: "an integer", float: "a number", bool: "a boolean (true/false, yes/no or 1/0)"}
_KINDS[str] = "a string"
#: pydantic's error types that say a value is of the right kind but out of its range
_RANGE_ERRORS = frozenset(
    {
        "greater_than",
        "greater_than_equal",
        "less_than",
        "less_than_equal",
        "multiple_of",
        "literal_error",
    }
)


def _kind(annotation: Any) -> tuple[str, bool]:
    """What a field of ``annotation`` holds, in words, and whether it may be null."""
    args = getattr(annotation, "__args__", ())
    optional = type(None) in args
    if optional:
        (annotation,) = [a for a in args if a is not type(None)]
    if getattr(annotation, "__origin__", None) is Literal:
        choices = [repr(a) for a in annotation.__args__]
        words = " or ".join([", ".join(choices[:-1]), choices[-1]] if len(choices) > 1 else choices)
        return words, optional
    return _KINDS.get(annotation, "a value"), optional


def _range(field: Any) -> str:
    """The range of a field's value, in words (``>= 1``, ``in (0, 1)``, ``a multiple of 32,
    >= 32``), from its constraints."""
    lo = hi = step = None
    for m in field.metadata:  # annotated_types' Ge, Gt, Le, Lt, MultipleOf
        if getattr(m, "ge", None) is not None or getattr(m, "gt", None) is not None:
            lo = ("[", m.ge) if getattr(m, "ge", None) is not None else ("(", m.gt)
        elif getattr(m, "le", None) is not None or getattr(m, "lt", None) is not None:
            hi = ("]", m.le) if getattr(m, "le", None) is not None else (")", m.lt)
        elif getattr(m, "multiple_of", None) is not None:
            step = m.multiple_of
    if lo and hi:
        text = f"in {lo[0]}{lo[1]}, {hi[1]}{hi[0]}"
    elif lo:
        text = f"{'>=' if lo[0] == '[' else '>'} {lo[1]}"
    elif hi:
        text = f"{'<=' if hi[0] == ']' else '<'} {hi[1]}"
    else:
        text = ""
    if step is not None:
        text = f"a multiple of {step}" + (f", {text}" if text else "")
    return text


def validation_messages(
    exc: ValidationError,
    sections: dict[str, type[Settings]],
    origin: Callable[[str], str],
    shown: Callable[[str, Any], Any] = lambda key, value: value,
    prefix: tuple[str, ...] = (),
) -> list[str]:
    """One line per problem of ``exc`` (raised validating a mapping of ``sections``):
    ``{origin(key)}: {key} must be {what}, got {value!r}``, or the unknown keys of a
    section with those it knows. ``key`` is the dotted path (``data.batch_size``);
    ``shown(key, value)`` is the value to print (an override's own text); ``prefix`` goes
    before each error's location (the section, when ``exc`` is one section's)."""
    lines: list[str] = []
    unknown: dict[str, list[str]] = {}
    for err in exc.errors():
        loc = [*prefix, *(str(p) for p in err["loc"])]
        if len(loc) < 2 or loc[0] not in sections:  # a whole section
            name = loc[0] if loc else ""
            if err["type"] == "extra_forbidden":
                unknown.setdefault("", []).append(name)
            else:
                lines.append(
                    f"{origin(name)}: section {name!r} must be a mapping, "
                    f"got {type(err['input']).__name__}"
                )
            continue
        section, name = loc[0], loc[1]
        key = f"{section}.{name}"
        if err["type"] == "extra_forbidden":
            unknown.setdefault(section, []).append(name)
            continue
        field = sections[section].model_fields[name]
        kind, optional = _kind(field.annotation)
        what = kind
        if err["type"] in _RANGE_ERRORS and err["type"] != "literal_error":
            what = _range(field) or kind
        if optional:
            what += " or null"
        if err["type"] == "finite_number":
            what += " (finite)"
        value = shown(key, err["input"])
        lines.append(f"{origin(key)}: {key} must be {what}, got {value!r}")
    for section, names in unknown.items():
        names = sorted(names)
        if not section:
            lines.append(f"{origin(names[0])}: unknown sections {names}; known: {sorted(sections)}")
            continue
        known = sorted(sections[section].model_fields)
        lines.append(
            f"{origin(f'{section}.{names[0]}')}: unknown keys {names} in {section!r}; "
            f"known: {known}"
        )
    return lines


def model_config_from_dict(raw: Any, where: str) -> ModelConfig:
    """The :class:`ModelConfig` a checkpoint saved; an ``InputError`` naming ``where`` for
    a key this version does not know or a value of the wrong kind or range."""
    if not isinstance(raw, dict):
        raise InputError(f"{where}: the model config must be a mapping, got {type(raw).__name__}")
    unknown = sorted(set(map(str, raw)) - set(ModelConfig.model_fields))
    if unknown:
        raise InputError(f"{where}: unknown model settings {unknown} (a newer dad3dheads?)")
    try:
        return ModelConfig.model_validate(raw)
    except ValidationError as exc:
        lines = validation_messages(
            exc, {"model": ModelConfig}, lambda key: where, prefix=("model",)
        )
        raise InputError("; ".join(lines)) from None
