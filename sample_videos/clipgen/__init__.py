"""Building blocks of the sample-clip generator: paths, motion, crash, GPS, world, rendering."""
