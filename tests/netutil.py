"""Helpers for tests on real Zenoh sessions (loopback only, multicast off, bounded waits)."""

from dsr.zenoh.testing import free_port, loopback_settings, wait_until

__all__ = ["free_port", "loopback_settings", "wait_until"]
