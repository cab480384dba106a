"""Task files: the schema, loading with line numbers, and the checks that need the hand model."""
