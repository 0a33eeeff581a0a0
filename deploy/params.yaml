# Parameters of every service, one block each; units in the names. A service refuses unknown
# keys. Override one key on the command line with `--set key=value`.

recorder:
  keys: "kinbot/**"
  flush_interval_s: 1.0
  chunk_size_bytes: 4194304
  compression: zstd
