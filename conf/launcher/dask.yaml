# An existing dask.distributed scheduler, through joblib's Dask backend:
#   launcher=dask launcher.address=tcp://HOST:8786
# Every worker must import this project (start it in the checkout, or install the
# package) and see paths.cache at the same path. A cluster on another host also
# needs a tracking server (tracking=server tracking.uri=http://HOST:5000).
name: dask
address: null
# Seconds to wait for the scheduler to answer before giving up with an error.
connect_timeout_s: 30
