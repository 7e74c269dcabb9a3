"""Built-in comparison suites (``adaptarm compare --suite NAME``): ``<NAME>.toml`` here."""
