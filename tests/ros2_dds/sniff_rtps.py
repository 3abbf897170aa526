"""Counts the RTPS datagrams seen on every interface for SECONDS, by
(interface, destination IPv4): the check that a loopback-only setup sends
nothing elsewhere (no multicast, nothing on the LAN). Needs root (an
AF_PACKET socket). `python3 sniff_rtps.py 60` while a test or a bench runs."""

import collections
import socket
import sys
import time

s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(0x0003))
s.settimeout(0.5)
end = time.time() + float(sys.argv[1])
seen = collections.Counter()
while time.time() < end:
    try:
        pkt, addr = s.recvfrom(70000)
    except socket.timeout:
        continue
    off = 14  # Ethernet header, lo included
    if len(pkt) < off + 28 or pkt[off] >> 4 != 4 or pkt[off + 9] != 17:
        continue
    udp = off + (pkt[off] & 15) * 4
    if pkt[udp + 8 : udp + 12] != b"RTPS":
        continue
    seen[(addr[0], socket.inet_ntoa(pkt[off + 16 : off + 20]))] += 1
print(dict(seen))
