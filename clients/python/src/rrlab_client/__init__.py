"""A small, typed client for the rrlab rolling-resistance server.

>>> from rrlab_client import Client, RrlabError, parameter
"""

from .client import Client, TraceSource, parameter
from .errors import Issue, RrlabError
from .history import COLUMNS as HISTORY_COLUMNS

__all__ = ["HISTORY_COLUMNS", "Client", "Issue", "RrlabError", "TraceSource", "parameter"]
__version__ = "0.1.0"
