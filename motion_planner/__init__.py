"""Motion planning: job ingest (G-code, point files) and the planners that time the path."""
