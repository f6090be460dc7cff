"""gRPC adapter: generated code in _gen/ (see build.py), servicer, error mapping, server."""
