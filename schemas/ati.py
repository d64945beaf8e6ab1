"""Status words of the ATI force sensors, as ``WrenchSample.status`` carries them.

Each driver stores its sensor's status word unchanged, so which bit means "error" depends on
the interface: the Net F/T's RDT record has a 32-bit status, the Net CANbus gauge answer a
16-bit one. A sample whose error bit is set is kept in the session, flagged, and left out of
curation.
"""

from __future__ import annotations

#: RDT record status (ATI Net F/T over UDP), bit 31: an error or a latched monitor condition.
RDT_STATUS_ERROR_BIT = 1 << 31
#: Net CANbus gauge-answer status, bit 15: any error.
NETCAN_STATUS_ERROR_BIT = 1 << 15
#: Net CANbus gauge-answer status, bit 14: a CAN bus error.
NETCAN_STATUS_BUS_ERROR_BIT = 1 << 14
