"""CAN, daemon side: the python-can transport and the codec of the protected DBC frames.

``transport``  pose frames in, velocity-command frames out
``codec``      DBC frames checked by rolling counter and CRC-8
"""
