"""Keys for a secure swarm: X.509 certificates and Zenoh configs for mutual TLS with access
control (:mod:`.pki`, :mod:`.zenoh_files`, :mod:`.init`), and MAVLink 2 signing keys
(written with :mod:`mavsign`)."""
