# Ray (mlnav/sim/runners.py): one actor per CPU, each holding a planner and an ORT session;
# trials go out in batches (one task per batch). address: null starts a local cluster of
# num_cpus CPUs (null = all cores) and stops it at the end; auto joins the cluster `ray start`
# made on this machine; ray://HEAD:10001 joins a remote one.
kind: ray
address: null
num_cpus: null
num_actors: null          # null = one per CPU of the cluster
batch_size: 2             # trials per task: fewer round trips, still balanced at the tail
threads_per_worker: 1
object_store_memory_mb: 256   # local cluster only: trial rows are small
