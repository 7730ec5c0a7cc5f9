"""Span mode: a device's links against the cable spans, through FCL and certified planes."""
