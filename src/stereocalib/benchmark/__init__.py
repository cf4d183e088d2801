"""The paper's benchmark, reproduced and extended: protocols, the resumable cell runner, and the tables."""
