#!/usr/bin/env bash
# Make a private CA and TLS certificates for the router, master, slave, dashboard, cli and observer.
#
#   deploy/make-certs.sh DIR [EXTRA_SAN ...]
#
# Every certificate gets CN=<name> and subjectAltNames DNS:<name>, DNS:localhost, IP:127.0.0.1 plus
# the EXTRA_SANs (e.g. IP:10.0.0.5 DNS:router.lab.example), so one set works on loopback and on the
# hosts you name. Keys are EC P-256, valid 825 days. Keep DIR/ca.key offline; copy to each host only
# ca.pem and that host's <name>.pem and <name>.key.
set -euo pipefail
dir=${1:?usage: make-certs.sh DIR [EXTRA_SAN ...]}
shift
mkdir -p "$dir"
cd "$dir"
san_extra=""
for s in "$@"; do san_extra="$san_extra,$s"; done

if [ ! -f ca.key ]; then
    openssl ecparam -name prime256v1 -genkey -noout -out ca.key
    openssl req -x509 -new -key ca.key -sha256 -days 3650 -subj "/CN=teleop-ca" -out ca.pem \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign"
fi
for name in router master slave dashboard cli observer; do
    openssl ecparam -name prime256v1 -genkey -noout -out "$name.key.ec"
    openssl pkcs8 -topk8 -nocrypt -in "$name.key.ec" -out "$name.key"  # PKCS#8, what Zenoh reads
    rm -f "$name.key.ec"
    openssl req -new -key "$name.key" -subj "/CN=$name" -out "$name.csr"
    printf 'subjectAltName=DNS:%s,DNS:localhost,IP:127.0.0.1%s\nextendedKeyUsage=serverAuth,clientAuth\nbasicConstraints=CA:FALSE\n' \
        "$name" "$san_extra" > "$name.ext"
    openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days 825 -sha256 \
        -extfile "$name.ext" -out "$name.pem" 2>/dev/null
    rm -f "$name.csr" "$name.ext"
done
chmod 600 ./*.key
echo "certificates in $(pwd): ca.pem and <name>.pem/<name>.key for router master slave dashboard cli observer"
