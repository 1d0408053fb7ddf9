"""The Zenoh runtime every process runs on: the session and its configuration (bus), the
wire format and key space (wire/), certificates and access control (pki, acl, query
limits), presence (liveliness, presence), the leader's succession over the bus, history
and receivers, the process scaffolding (process, lifecycle, the scenario service), links,
counters and log throttles.  It builds on the shared domain in common/ (model, formation,
reference, sensors, the scenario), which never imports it."""

import common  # noqa: F401  one BLAS thread per process (common/__init__.py)
