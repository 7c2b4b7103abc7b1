"""The validation plumbing of the TOML files, now :mod:`quadadrc.config.base` (this module
keeps the names its callers import)."""
from quadadrc.config.base import (MAX_FILE_BYTES, MAX_NESTING, ProblemsError, Strict, TomlSyntaxError, format_value,
                                  nesting_depth, parse_toml_text, read_toml_file, strictly_increasing,
                                  validation_problems)

__all__ = ["ProblemsError", "Strict", "format_value", "parse_toml_text", "read_toml_file", "TomlSyntaxError",
           "strictly_increasing", "validation_problems", "nesting_depth", "MAX_FILE_BYTES", "MAX_NESTING"]
