"""reflexgait app: command line and Viser web UI on top of reflexcore."""
