"""One module per step the operator goes through."""
