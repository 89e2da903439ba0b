"""The JSON contract, kept as an import path: its models live with the results they
describe, in :mod:`twrctl.api.contract`."""
from ..api.contract import *  # noqa: F401,F403 - re-exported
from ..api.contract import MODELS, SCHEMA_VERSION, document, dumps, emit  # noqa: F401
