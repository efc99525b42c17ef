"""The host-side solver: AN012's "send the data to VectorNav's engineers" path, done locally.

``data`` reads and writes sample files, ``ellipsoid`` holds the geometric fits, ``align`` the
alignment with gravity, ``fit`` the model ladder and the Solution, ``coverage`` where the field was
seen from, ``metrics`` the verification, ``formats`` other tools' conventions. Needs numpy.
"""
