"""Studies: many realizations of update, their file, runner (Dask), store and report.

It reads model and measured files through jaxupdate.io, in the workers too.
"""
