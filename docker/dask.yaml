# Dask config for the workers started from this image (the Dockerfile copies it to /etc/dask/).
# Dask's nanny sets MALLOC_TRIM_THRESHOLD_=65536 in every worker it spawns. Any malloc threshold
# turns off glibc's dynamic mmap threshold, so PyTorch's training tensors are mmapped and unmapped
# on every step (about 30x the page faults; issue 16's benchmark). null unsets it.
# For your own cluster, put this file in /etc/dask/, ~/.config/dask/ or $DASK_CONFIG on every worker.
distributed:
  nanny:
    pre-spawn-environ:
      MALLOC_TRIM_THRESHOLD_: null
