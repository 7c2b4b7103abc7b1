"""Build hook: compiles the C core (core/) into the cffi extension quadadrc._core."""
from setuptools import setup

setup(cffi_modules=["src/quadadrc/_build_core.py:ffibuilder"])
