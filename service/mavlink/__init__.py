"""MAVLink, daemon side: byte pipes, links, the autopilot transport, streams, engage rules.

``wire``        UDP, TCP and serial byte pipes on the asyncio loop
``link``        one MAVLink 2 link: parser, signing, heartbeats, reply peers
``transport``   an ArduPilot Rover as the daemon's transport (pose in, setpoints out)
``streams``     watching the autopilot's stream rates, asking again when they drop
``engage``      when auto_engage may act, and when it must give up
``statustext``  reassembling chunked STATUSTEXT
``telemetry``   what the daemon publishes to a ground station
"""
