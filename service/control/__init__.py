"""The control loop: the fixed-rate pump, one control tick, and the safety state machine.

``scheduler``  absolute deadlines, skipped late ticks, loop statistics
``tick``       one pass: pose in -> safety -> reference -> tracker -> limits -> command
``safety``     when the daemon may move the rover, and how it stops
"""
