#!/bin/sh
# Make a site's zenoh TLS material: a private CA and one certificate per identity.
# Usage: make-certs.sh DIR [IDENTITY ...]    (default identities: controller operator viewer)
# The common name (CN) is the identity the access-control list in site-*.json5 matches.
# Keys are EC P-256; certificates carry serverAuth and clientAuth and are valid 825 days.
#
# DIR/ca.pem and DIR/<identity>.{pem,key} are what the parties get; the CA's private key
# is kept apart, in DIR/ca-private/ca.key, and never goes to a board or an operator.
# DIR/board/ holds exactly what a board needs (ca.pem, controller.pem, controller.key):
# deploy/install.sh --tls DIR/board. Run it again with new identities to add them.
set -eu
dir=${1:?usage: make-certs.sh DIR [IDENTITY ...]}
shift
ids=${*:-controller operator viewer}
mkdir -p "$dir"
cd "$dir"
umask 077
mkdir -p ca-private
if [ -e ca.key ] && [ ! -e ca-private/ca.key ]; then mv ca.key ca-private/ca.key; fi  # old layout
if [ ! -e ca.pem ]; then
    openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
        -keyout ca-private/ca.key -out ca.pem -days 825 -subj "/CN=pss-site-ca" 2>/dev/null
fi
for cn in $ids; do
    openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -keyout "$cn.key" \
        -out "$cn.csr" -subj "/CN=$cn" 2>/dev/null
    printf "subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n" > "$cn.ext"
    openssl x509 -req -in "$cn.csr" -CA ca.pem -CAkey ca-private/ca.key \
        -CAserial ca-private/ca.srl -CAcreateserial -out "$cn.pem" -days 825 \
        -extfile "$cn.ext" 2>/dev/null
    rm -f "$cn.csr" "$cn.ext"
done
chmod 644 ca.pem ./*.pem
if [ -e controller.pem ]; then
    mkdir -p board
    cp ca.pem controller.pem controller.key board/
fi
echo "TLS material for: $ids in $dir (CA key: $dir/ca-private/ca.key, keep it off the boards;"
echo "a board's files: $dir/board)"
