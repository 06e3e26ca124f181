"""nefsac: fast, accurate two-view geometry with neurally filtered minimal samples."""
__version__ = "0.1.0"
