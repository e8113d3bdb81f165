"""Result records with provenance and their rendering (tables, plots)."""
