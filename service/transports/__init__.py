"""Transports: one small async interface, a lazy backend registry, the in-memory backend.

``base``      the Transport ABC and the events it yields
``registry``  backend by link URL kind (MAVLink in ``..mavlink``, CAN in ``..canbus``)
``memory``    an in-process backend, like python-can's ``virtual`` interface
"""
