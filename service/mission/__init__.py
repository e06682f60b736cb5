"""Missions: what the daemon drives, how it is stored, and the MAVLink mission protocol.

``model``     the mission as uploaded, and its waypoints in local ENU
``store``     one JSON file, replaced atomically, reloaded at start-up
``protocol``  shared pieces of the mission protocol: constants, item encoding, timeouts
``server``    the daemon's mission server (upload, download, clear, set-current)
``client``    the client side (the CLI's upload, download, clear)
``files``     waypoint files: QGC WPL 110, YAML and CSV, with validation
"""
