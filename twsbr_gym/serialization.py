"""JSON-ready values: numpy scalars and arrays become Python values, NaN and inf become null."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["jsonable"]


def jsonable(obj: Any) -> Any:
    """Python values for ``json.dumps(..., allow_nan=False)`` (no NaN/inf: they become null)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


MARKDOWN_LITERAL = {ord(ch): f"&#{ord(ch)};" for ch in "&<>\"'|`*_[]{}$\\#!~:"}
"""The characters a label may not hand to Markdown, its extensions (attribute lists ``{: ...}``,
math ``$...$``) or HTML as marks, as character references."""


def markdown_text(text: Any) -> str:
    """``text`` as literal Markdown table text: HTML, ``|``, backticks, emphasis and link marks as
    character references (one pass), a newline as a space."""
    return " ".join(str(text).splitlines()).translate(MARKDOWN_LITERAL)


def markdown_code(text: Any) -> str:
    """``text`` as one inline Markdown code span: fenced by more backticks than it holds in a row,
    padded where it starts or ends with one, a newline as a space."""
    import re

    flat = " ".join(str(text).splitlines())
    fence = "`" * (max((len(run) for run in re.findall(r"`+", flat)), default=0) + 1)
    pad = " " if flat.startswith("`") or flat.endswith("`") else ""
    return f"{fence}{pad}{flat}{pad}{fence}"
