"""The designer's tools: admissible joint ranges, workspace paving, penetration depths and swept
volumes."""
