"""Device interfaces the drivers use as they would use hardware, and their transports."""
