"""The throughput benchmark, `python -m ail.bench` (`make bench`): `suite` runs every
measurement and writes bench.json and its table; `td3` measures the TD3 update against the
CPU's matmul peak and profiles it and the discriminator; `population` times whole runs late in
a run as populations of 1 and 5."""
