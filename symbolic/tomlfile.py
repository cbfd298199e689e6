"""Reading a TOML input file (design files, plant files) with one-line errors."""

from __future__ import annotations

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib


def read(path, what: str, error) -> dict:
    """The tables of the TOML file ``path``; ``error`` (an exception class) names ``what``
    file it is when it cannot be read, is not UTF-8 or is not TOML."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise error(f"cannot read {what} file {path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{what} file {path} is not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what} file {path} is not valid TOML: {str(exc).splitlines()[0]}") from None
