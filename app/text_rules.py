"""What text the service stores may hold: no control characters, and no characters a reader
cannot see. One rule for the API's request bodies (``app.schemas.common``) and the IMU files'
metadata (``app.imu.io``). Pure code: imports nothing of the service.
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Callable

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")


def at_position(i: int) -> str:
    """Where a refused character is, as the API's messages say it (0-based)."""
    return f"at position {i}"


def reject_control_characters(value: str, *, where: Callable[[int], str] = at_position) -> str:
    """A text field or query string: no NUL or other control character (C0, DEL, C1).
    ``where(i)``: the words for the character's place (index ``i``) in the message."""
    m = _CONTROL.search(value)
    if m:
        raise ValueError(
            f"contains the control character U+{ord(m.group()):04X} {where(m.start())}"
        )
    return value


_JOINERS = frozenset("\u200c\u200d")  # ZERO WIDTH NON-JOINER, ZERO WIDTH JOINER


def _joins_letters(value: str, i: int) -> bool:
    """Whether ``value[i]`` is a zero-width non-joiner or joiner between two letters, where it
    is part of a word's spelling (Persian "Mehr\u200cdad", Devanagari conjuncts; a combining
    mark such as a virama counts as part of the letter it follows)."""
    return (
        value[i] in _JOINERS
        and 0 < i < len(value) - 1
        and unicodedata.category(value[i - 1])[0] in "LM"
        and unicodedata.category(value[i + 1])[0] in "LM"
    )


def _invisible(value: str, i: int, *, text: bool) -> bool:
    """Whether ``value[i]`` is a character a reader cannot see: a format character (Unicode
    category Cf: zero width space/joiner, byte order mark, bidi controls, soft hyphen) or a
    line or paragraph separator; in an identifier (``text`` false) also a space other than
    U+0020 (no-break, ideographic, ...). In text a zero-width (non-)joiner between letters is
    visible in how the word is drawn."""
    category = unicodedata.category(value[i])
    if category == "Cf":
        return not (text and _joins_letters(value, i))
    return category in ("Zl", "Zp") or (not text and category == "Zs" and value[i] != " ")


def reject_invisible_characters(value: str, *, text: bool = False,
                                where: Callable[[int], str] = at_position) -> str:
    """An identifier (MRN, device serial): none of the characters that look like nothing or
    like a plain space, so "MRN-001\u200b" cannot be stored beside "MRN-001" (the duplicate
    checks compare exactly). With ``text``, the rule of names and labels: no bidi control
    (U+202E shows "Ada" as "adA") or other invisible format character, spaces of any kind
    kept, a zero-width (non-)joiner kept between letters (:func:`_invisible`). ``where`` as
    in :func:`reject_control_characters`."""
    for i, ch in enumerate(value):
        if _invisible(value, i, text=text):
            name = unicodedata.name(ch, "unnamed")
            rule = (
                "text may not hold bidirectional controls or other invisible format "
                "characters (a zero-width joiner or non-joiner only between letters)"
                if text
                else "an identifier may not hold zero-width, format or non-ASCII space "
                "characters"
            )
            raise ValueError(
                f"contains the invisible character U+{ord(ch):04X} ({name}) {where(i)}; "
                f"{rule}"
            )
    return value
