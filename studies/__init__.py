"""One-off studies behind documented figures (each module's docstring names its figure). Not part of
the product: ``eval/`` holds the product's commands."""
