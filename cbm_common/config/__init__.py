"""The config file, read and written in one place (``docs/configuration.md``).

Files:

* ``sections.py``: :data:`SECTIONS`, every section a config may have and the stage that reads it, and
  :class:`Section`, the schema (the keys) a stage gives for each of its sections;
* ``reader.py``: :func:`read_config` and :func:`parse_config`: a file is read once into a
  :class:`ConfigDocument`, or refused with one :class:`~cbm_common.InputError` (file, bytes, syntax,
  section names); the document then travels to the reader of each section;
* ``writer.py``: :func:`dumps` and :func:`write_config`: the one TOML layout of every file the toolkit
  writes, checked to read back as written.

This package imports no stage: each stage keeps the knowledge of its own sections and hands its
:class:`Section` to the document when it reads one.
"""

from cbm_common.config.reader import ConfigDocument, parse_config, read_config
from cbm_common.config.sections import SECTIONS, Section
from cbm_common.config.writer import dumps, write_config

__all__ = ["SECTIONS", "ConfigDocument", "Section", "dumps", "parse_config", "read_config", "write_config"]
