"""Files in and out: result formats, measurement readers, SSP archives."""
