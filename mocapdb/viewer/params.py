"""Query-string parameters of the JSON API, checked, and the errors a request can get.

Every value a client sends is parsed here into a typed value or refused with a 400 whose
message names the parameter, the constraint and the value (``'k' must be an integer in
1..100 (got 'ten')``), so that no bad input reaches SQL or a kernel as a string.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

# What a number in a query string may look like: ASCII digits only (Python's int() and
# float() also take full-width and other Unicode digits, '1_000', surrounding blanks, 'inf'
# and 'nan', none of which a client means as a number here).
_INTEGER = re.compile(r"[+-]?[0-9]+", re.ASCII)
_NUMBER = re.compile(r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]+)?", re.ASCII)


class ApiError(Exception):
    """An answer other than 200: ``status`` and a one-line message for ``{"error": ...}``."""

    def __init__(self, status: int, message: str, headers: dict | None = None):
        super().__init__(message)
        self.status = status
        self.message = message
        self.headers = headers


def bad_request(message: str) -> ApiError:
    return ApiError(400, message)


def not_found(message: str) -> ApiError:
    return ApiError(404, message)


class Params:
    """The query parameters of one request; an empty value counts as absent."""

    def __init__(self, query: Mapping[str, str], allowed: tuple[str, ...] | None = None):
        self._query = query
        # A repeated parameter (?step=2&step=3) has no one meaning: refused, not the last
        # one taken (a plain mapping, as tests pass, cannot repeat a key).
        getlist = getattr(query, "getlist", None)
        if getlist is not None:
            for name in query:
                if len(getlist(name)) > 1:
                    raise bad_request(
                        f"parameter {name!r} is given {len(getlist(name))} times (give it once)"
                    )
        if allowed is not None:
            unknown = sorted(set(query) - set(allowed))
            if unknown:
                raise bad_request(
                    f"unknown parameter {unknown[0]!r} (this endpoint takes "
                    f"{', '.join(allowed) or 'none'})"
                )

    def text(self, name: str, default: str | None = None, *, max_len: int = 200) -> str | None:
        value = self._query.get(name)
        if value is None or value == "":
            return default
        if len(value) > max_len:
            raise bad_request(f"'{name}' must be at most {max_len} characters (got {len(value)})")
        return value

    def choice(self, name: str, choices: tuple[str, ...], default: str) -> str:
        value = self.text(name, default)
        if value not in choices:
            raise bad_request(f"'{name}' must be one of {', '.join(choices)} (got {value!r})")
        return value

    def integer(
        self, name: str, default: int | None, lo: int = 0, hi: int = 2**31 - 1
    ) -> int | None:
        raw = self.text(name)
        if raw is None:
            return default
        value = int(raw) if _INTEGER.fullmatch(raw) else None
        if value is None or not lo <= value <= hi:
            raise bad_request(f"'{name}' must be an integer in {lo}..{hi} (got {raw!r})")
        return value

    def number(self, name: str, default: float | None, lo: float, hi: float) -> float | None:
        raw = self.text(name)
        if raw is None:
            return default
        value = float(raw) if _NUMBER.fullmatch(raw) else None
        if value is None or not lo <= value <= hi:
            raise bad_request(f"'{name}' must be a number in {lo:g}..{hi:g} (got {raw!r})")
        return value

    def flag(self, name: str) -> bool:
        raw = self.text(name)
        if raw is None:
            return False
        if raw.lower() in ("1", "true", "yes", "on"):
            return True
        if raw.lower() in ("0", "false", "no", "off"):
            return False
        raise bad_request(f"'{name}' must be true or false (1/0, yes/no; got {raw!r})")
