"""Writing and reading files durably (atomic replace, JSON), below every other package."""
