"""Running a batch job on many processes and machines, bpy-free: per-sample claims in a
shared folder (``claims``), shards from ``--shard i/N`` or a job array's environment
(``shards``), and checking and merging finished folders (``verify``)."""
