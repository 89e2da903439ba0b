"""Writing ``--json`` documents, kept as an import path (:mod:`twrctl.api.jsondoc`)."""
from ..api.jsondoc import SCHEMA_VERSION, document, dumps, emit, finite, short  # noqa: F401
