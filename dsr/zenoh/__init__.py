"""dsr over Zenoh: the only package that imports ``zenoh``.

- :mod:`~dsr.zenoh.keys`: the key layout of a graph (the one place it is written);
- :mod:`~dsr.zenoh.framing`: graph messages in Zenoh samples (pure, bytes in and out);
- :mod:`~dsr.zenoh.sender`: inline puts under a token bucket, a coalescing sender thread;
- :mod:`~dsr.zenoh.transport`: :class:`ZenohTransport`, a replica's transport with every
  capability of :mod:`dsr.transport`;
- :mod:`~dsr.zenoh.session`: opening sessions (zero-config rendezvous on one host, modes,
  endpoints, config files);
- :mod:`~dsr.zenoh.streams`: RGB-D frames beside the graph (imported on its own: numpy).

It may import the rest of :mod:`dsr`; nothing in :mod:`dsr` outside it imports it.
"""

from dsr.zenoh.keys import GraphKeys, check_graph_name
from dsr.zenoh.session import ZenohSettings, ZenohSetupError, open_session
from dsr.zenoh.transport import ZenohTransport

__all__ = [
    "GraphKeys",
    "ZenohSettings",
    "ZenohSetupError",
    "ZenohTransport",
    "check_graph_name",
    "open_session",
]
