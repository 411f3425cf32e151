"""Exceptions of slk: every error the Rust core reports is an ``SlkError``.

The classes are created by the extension module when it loads (so raising one never needs an
import that could fail) and re-exported here.
"""

from slk._slk import FileError, InvalidValue, SlkError

__all__ = ["SlkError", "InvalidValue", "FileError"]
