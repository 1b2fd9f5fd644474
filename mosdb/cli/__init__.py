"""The ``mosdb`` command line: a thin click layer over library functions."""
