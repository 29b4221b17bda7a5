"""Environment and prior throughput for both tasks, in one run.

Navigation: steps/s through TorchRL (n = 1 and per world at n = 8) against
bare mj_step + mj_multiRay, and one APF call on 32 tiled samples. Panda:
steps/s through TorchRL and the RRMC / MMC prior call times.

Prints one JSON object as its last line.
"""

from __future__ import annotations

import json

import throughput_nav
import throughput_panda


def main() -> None:
    result = {**throughput_nav.measure(), **throughput_panda.measure()}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
