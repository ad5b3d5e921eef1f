"""Agents of the CORTEX reference system and the ``cortex`` command line."""
