"""mtlfd: Multi-task Learning from Demonstration for end-to-end driving on highway-env."""

__version__ = "0.1.0"
