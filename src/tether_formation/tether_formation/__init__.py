"""Planning and flying tether-reeling maneuvers of a spinning three-satellite formation."""
