"""Freed image-sized buffers are reused without page faults once keep_freed_memory() ran."""
import subprocess
import sys

FAULTS_OF_ALLOCATIONS = """
import resource, sys
from weed_common.memory import keep_freed_memory
if sys.argv[1] == 'keep':
    assert keep_freed_memory()
buffers = [bytearray(3 * 1024 * 1024) for _ in range(2)]   # a 1280x800 rgb8 image, twice (two buffers a hop)
del buffers
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    buffers = [bytearray(3 * 1024 * 1024) for _ in range(2)]
    del buffers
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def faults(mode: str) -> int:
    return int(subprocess.run([sys.executable, '-c', FAULTS_OF_ALLOCATIONS, mode], check=True, capture_output=True,
                              text=True).stdout)


def test_freed_image_buffers_are_reused_without_page_faults():
    default, kept = faults('default'), faults('keep')
    # Each fresh 3 MB buffer costs about 768 faults of 4 KB pages; reused ones cost none.
    assert default > 20 * 768 / 2, default
    assert kept < 100, kept
