# Shim for the older pip of Raspberry Pi OS Bullseye; all metadata lives in setup.cfg.
from setuptools import setup

setup()
