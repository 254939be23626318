"""The test suite, a package so that each test module is imported once, as ``tests.<name>``."""
