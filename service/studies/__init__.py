"""Design studies (docs/studies.md): many certified verifications of one base design.

`document` reads a study document into a `Study` (its parameters and points),
`points` verifies one point (the task a Dask worker runs), `engine` runs the points
on Dask distributed (a local cluster or an existing scheduler), `optimiser` searches
the parameters for the largest certified clearance, `tables` writes the results as
CSV and Parquet and `report` draws them as one HTML page.
"""
