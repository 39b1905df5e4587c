"""fullcar."""
