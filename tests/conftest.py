import os

# Tests must not depend on how many threads the machine gives torch.
os.environ.setdefault("OMP_NUM_THREADS", "2")
