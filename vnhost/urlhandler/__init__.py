"""pyserial URL handlers of vnhost: ``vnsim://`` is the simulated VN-100 (``protocol_vnsim``)."""
