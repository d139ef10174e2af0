"""What a run leaves behind: run records, step timelines, bags, JSON files, throttled logs."""
