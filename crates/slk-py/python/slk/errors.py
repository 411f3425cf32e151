"""Exceptions of slk: every error the Rust core reports is an ``SlkError``."""


class SlkError(Exception):
    """Base class of every error slk raises."""


class InvalidValue(SlkError, ValueError):
    """A bad value: wrong shape or dtype, a NaN, a bad formula, a damaged model file, a bad config."""


class FileError(SlkError, OSError):
    """A file could not be read or written."""


__all__ = ["SlkError", "InvalidValue", "FileError"]
