"""Sample dictionaries shared by every dataset (synthetic and real) and the trainer."""
