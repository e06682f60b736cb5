"""The control loop: the fixed-rate pump and one control tick, step by step.

``scheduler``  absolute deadlines, skipped late ticks, loop statistics
``tick``       one pass: pose in -> safety -> reference -> tracker -> limits -> command
``safety``     which poses to believe (PoseGate), when the rover may move (SafetyMonitor)
``reference``  the mission, its path (built off the tick), the governor along it
``limits``     the final guard: clamp, slew, the stopping ramp, the last command sent
"""
