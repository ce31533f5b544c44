#!/usr/bin/env bash
# Measures how late a bag's messages reach a recorder in another process: plays BAG into
# `bag record`, then prints the recorded duration and the largest delay between a
# message's publication (source timestamp) and its reception.
#   ./ws bash tools/bag_transport_delay.sh [BAG]          (default: bags/cones_stereo)
# Run it with FASTRTPS_DEFAULT_PROFILES_FILE= (empty) to compare with Fast DDS's defaults.
set -euo pipefail
bag="${1:-bags/cones_stereo}"
out="$(mktemp -d)/recorded"
tool="$WEEDBOT_ROOT/install/weed_bag/lib/weed_bag/bag"  # ./ws sets WEEDBOT_ROOT
"$tool" record --all -o "$out" --no-progress > /dev/null 2>&1 &
recorder=$!
sleep 1
"$tool" play "$bag" --wait-for-subscribers 10 --no-progress > /dev/null 2>&1
kill -INT "$recorder"
wait "$recorder"
python - "$bag" "$out" <<'PY'
import sys
from weed_bag import BagReader
played, recorded = BagReader(sys.argv[1]), list(BagReader(sys.argv[2]).messages())
delays = [(m.log_time_ns - m.publish_time_ns) / 1e6 for m in recorded]
span = (recorded[-1].log_time_ns - recorded[0].log_time_ns) / 1e9
print(f'{len(recorded)}/{played.metadata.message_count} messages; bag spans '
      f'{played.metadata.duration_ns / 1e9:.2f} s, recording spans {span:.2f} s; '
      f'publication-to-reception delay median {sorted(delays)[len(delays) // 2]:.1f} ms, max {max(delays):.1f} ms')
PY
rm -rf "$(dirname "$out")"
