"""Flying a plan: the Eq. 22 tension law, commanded-length profiles and the libration feedback."""
