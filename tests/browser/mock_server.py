#!/usr/bin/env python3
"""Stand-in for `needlepick run` that serves the status page and speaks its API.

Serves web/ at /, web/node_modules/X at /vendor/X, GET /api/status and GET /healthz, and the
JSON-RPC 2.0 WebSocket at /ws, all on one port. A fake task runs
IDLE → FOLLOWING → APPROACHING → GRASPING → RETURNING → DONE over about 5 s after `start_grasp`,
with telemetry for every topic the page shows (robot, needle, task, timing, camera, scene).

Once listening it prints one JSON line, as `needlepick run` does:
    {"url": "http://127.0.0.1:PORT/#token=TOKEN", "port": PORT, "token": "TOKEN"}

Needs only Python 3 and Debian's python3-websockets (10.x, legacy server API).
Run:  /usr/bin/python3 tests/browser/mock_server.py --port 0 [--auto-enable] [--outcome missed]
"""

import argparse
import asyncio
import base64
import http
import json
import logging
import math
import mimetypes
import random
import secrets
import signal
import sys
import time
from pathlib import Path

import websockets
from websockets.datastructures import Headers

WEB_ROOT = Path(__file__).resolve().parents[2] / "web"
VENDOR_ROOT = WEB_ROOT / "node_modules"
MAX_MESSAGE_BYTES = 64 * 1024
TELEMETRY_TOPICS = ("robot", "needle", "task", "timing", "camera", "scene")
MOTION_METHODS = {"start_grasp", "home", "enable", "disable", "reset"}
ACTIVE_STATES = ("FOLLOWING", "APPROACHING", "GRASPING", "RETURNING")
# Seconds spent in each active state of the fake task.
STATE_SECONDS = {"FOLLOWING": 1.0, "APPROACHING": 1.5, "GRASPING": 0.8, "RETURNING": 1.5}
HOME_TIP_R_M = (0.0, 0.0, -0.10)
CAMERA_R_M = (0.0, 0.11, -0.03)
CAMERA_BASELINE_M = 0.005
FOCAL_PX = 700.0
IMAGE_SIZE = (640, 480)

# A 320x240 JPEG of a checkerboard pad on tissue-coloured background (made with a canvas in
# Chromium); the page scales it to the 640x480 canvas. Static: the overlays are what move.
CAMERA_JPEG_B64 = "".join("""
/9j/4AAQSkZJRgABAQAAAQABAAD/4gHYSUNDX1BST0ZJTEUAAQEAAAHIAAAAAAQwAABtbnRyUkdCIFhZWiAH4AABAAEAAAAA
AABhY3NwAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAQAA9tYAAQAAAADTLQAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAA
AAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAlkZXNjAAAA8AAAACRyWFlaAAABFAAAABRnWFlaAAABKAAAABRiWFlaAAABPAAA
ABR3dHB0AAABUAAAABRyVFJDAAABZAAAAChnVFJDAAABZAAAAChiVFJDAAABZAAAAChjcHJ0AAABjAAAADxtbHVjAAAAAAAA
AAEAAAAMZW5VUwAAAAgAAAAcAHMAUgBHAEJYWVogAAAAAAAAb6IAADj1AAADkFhZWiAAAAAAAABimQAAt4UAABjaWFlaIAAA
AAAAACSgAAAPhAAAts9YWVogAAAAAAAA9tYAAQAAAADTLXBhcmEAAAAAAAQAAAACZmYAAPKnAAANWQAAE9AAAApbAAAAAAAA
AABtbHVjAAAAAAAAAAEAAAAMZW5VUwAAACAAAAAcAEcAbwBvAGcAbABlACAASQBuAGMALgAgADIAMAAxADb/2wBDAA0JCgsK
CA0LCgsODg0PEyAVExISEyccHhcgLikxMC4pLSwzOko+MzZGNywtQFdBRkxOUlNSMj5aYVpQYEpRUk//2wBDAQ4ODhMREyYV
FSZPNS01T09PT09PT09PT09PT09PT09PT09PT09PT09PT09PT09PT09PT09PT09PT09PT09PT0//wAARCADwAUADASIAAhEB
AxEB/8QAGwABAAIDAQEAAAAAAAAAAAAAAgABAwUGBAf/xAA6EAACAQMBAwgIBgMBAQEBAAAAAQIDBBEFEiFUBhMUFjFRktEV
IkFxgZOj4VNjkaGxwTJCYVLxYnL/xAAYAQEBAQEBAAAAAAAAAAAAAAAAAQIDBP/EABkRAQEBAQEBAAAAAAAAAAAAAAABEQIh
Qf/aAAwDAQACEQMRAD8A4tCREWkcntWkJIiRaIq0i0iJCSAiQkiJCSCqSEkRISRFUkJIiQkgKSLwXgtIKrBeC8F4IKwTAsEw
FHBeBYJgA4KwPBMADBWB4JgAYKwPBWAgYKaHgrBQGgtGRoLQQGgtGRoLQAaC0ZGgtFRjaKaG0FoIDQWhspoDGwsbRTKi0JIp
ISILQkikJIKtISRSEkFWkWkRISRFRISREhJBVJCSIkJIgpIvBaRaQVMEwJIvAUcF4FgmADgvAsEwAcFYHgmABgrA8EwBjwTA
8FYAx4KaMmAtBAaC0ZGgtFQGgtGRoLQGNopobQWEBoLQ2gsqA0FjaCwgNBY2FoItCRSEgq0NFISCrSEikJEVaLSIkJBUSEkR
ISRBEhJESLSCokJIiQkgqsF4LSLSIKwXgvBeAo4JgeCYAGCYHgmABgrA8FYAGCsDwU0AGgtGTAWioDQWhtFNBGNoLRkaC0EB
oLQ2gtFAYWhsLCAwNGRhZUY2FjYWEWhIpCQCQkUhIKtCRSEiKtISIhIKiQkiISIqJCSIkJBUSLSLSLSIqJFpFpFpATBMCSLw
FHBMDwTAAwTA8EwBjwTA8FNAY8FNDaKaCMbRTQ2imgMbQWjIwtFRjaC0ZGFhGNhaMjCyoxsLGwsIDCxsLKjGwsbCwi0JFISC
khIKGiKtCRSEgq0NBQ0RVoSKQkFWhIpCRBaQkiItIKtISREi0gqJF4LSLSIqsEwLBeABgmB4KwAMFYG0U0AGgtDaKaKjG0Fo
bKYRjYWNhYAYWNhZUBgZkYGEBhY2FlQGBmRgYQGFjYWVEQkUhIBISChoirQ0FCQUkJFISIpISChoKtCRSEiKSEkFDQVaEkUh
IirSLSIhJAVgvAkiBRwVgZMAY8FNDaCwgNBY2gsAMLGwMqAwsbCwgMLGwMqAwsbCwgMDGwsqAwsbAwgMLGwsqIhIKEgGhIKE
iKSGgoSCkhIKGiKSEgoSCkhoKEiKSGgIaCkhIKGiKtCRSEgqEIQCEIQCmFjYWAGFjYGEFgY2BlQWBjYWEBhYmFlQGFjYGEFg
Y2FlQGFiYWEBhYmFlRENAQkA0JBQkRTQkFCQUkNAQ0RSQkFCQU0JAQ0RSQ0BCQU0JAQ0RTQkBCTCrIQgEIQgEYWWwsAsLEwM
IpgY2BlQWFiYGEFhYmFlQWBiYWEFhYmFlQGFiYWEFgYmFlREJBQkA0JAQ0RSQ0BCQU0JAQ0RTQkBCQV7NOt+kXUYteqvWl7j
oFa2/D0vAjQafq1lZQnGpzjqN73GO49nWSw7q3hXmakcO+trZu3toxcpUKSSWW9hHEXN3Orc1KlOUoQlJuMYvCS9h0s9Sjqt
tWtdPjPnZQ3uawkvbvNT1cv/AMnx/YrO1rVXrfiz8TOn5NUFUsZ1q6VRyniO3vwl7/iavq5qH5Pi+xsbHWbGwtKdrLnHKnlS
cY5Ted+PiF2t30eh+BT8CNbyhULfS3KlCMJymoqUVh9/9FdZLDureFeZ572t6foKhYJp0pKc+c3expEw2ue6RX/GqeJl9Ir/
AI1TxM2XVy/76Pi+xOrl/wDk+P7F8NrrOj0PwafhRXR6H4NPwo1fWSw7q3h+5Oslh3VvCvMmG1p+UDnQ1ScaUpQg4xajF4XZ
9jWdIrfjVPEzd31F69cKvYYxTioS5zc+1s8/Vy//ACfF9im1k5N1VVvalGviopQzHb34a950nRrf8Cl4Ec9ZaRe6fdwu5824
UsuSjLLxjfg93WSw7q3hXmTDa9t3ZUq1rVp06cITlF7MopJp+zecNKrWTadSaa7fWZ1fWSw7q3hXmaeemz1S4rXWnuHMyn2T
eGn2vd8Sptarnqv4s/EzYW9XnaKb7VuZk6uX/wCV4/sOno19axnUnzbgllqMssljXHWVjYWWwsy7iwsTAwimBiYWVBYWJgYQ
WFiYWVFIaAhIBoSAhoikhoCEgpoSAhIimiq1Tm6Tl7fYRGxoaGr22hVq1pU871FLO7vLE6uRzhDpuq9Hip+FBq8m7elSnVnd
zUYRcn6q7Ebed6eS1tzVlO4kvWrS3e5ffJvDkrflHO3oU6NO1hswior1mZetFbhafiZFdFeVuj2dat/4g2vfjccBk6S2v6uv
KrZTgqMHHalOLy9zW4XVejxU/CgOZOn5JQxRuan/AKko/ovuV1Xo8VPwowO9egVZ2VGCrLKm5SeHlpbgOpIcv1orcLT8TJ1o
rcLT8TINCUdP1Xo8VPworqvR4qfhRRi5JTxVuYd8Yv8ATPmdKc9Oz6v05XtGbrN+o4yWFhvt/Ywdaa3C0/EwOneGmnvTPnt3
S6PdVaP/AIm4/ozddaK3C0/Ey7awpa66t7Ko6M3PZlCKytyW8Dnjd8l7nm72dvJ+rVjle9fbJ6+q9Hip+FDocnYW9eFandT2
oSUlmIRvAvDWH2HN1OUtxTqSpztaalBuLW0+1A60VuFp+JgVfUHbXU6f+vbH3HlY7jV3f1IKpRjTayk0+0xszZj0c3YphZbC
yKpgYmFlQWFiYGEUwMTCyopCQENANCQEJEDQkBCQU0JAQkFeqzoO5uYUl2N733I6uKUYqMVhJYSOSstWpafUnmg6k2sZUsYR
7etNPhJeP7Fkcu7tdEajlLdczpyoxfrVpY+C3v8Ar9TydaafCS8f2Hc6fW1uNG75xUIOHq02stb+34lYcyWb/qvV4uHgfmTq
vU4uHgfmUenknR2bevXf+8lFfD/6dAcvbazS0qk7JUHVdKUk5qWNp5M3WmnwkvH9iDojiNcqc5rFw+6Sj+iSNt1pp8JLx/YF
Xk/Vu6s7l3EYus3PZ2c4zvwFc6Q6DqvU4uHgfmTqvU4uHgfmB05DnetNPhJeP7E600+El4/sBsdejt6NcLuSf6NHEnRVuUFO
8pStXbShzy2Npzzs53Z7AdV6nFw8D8wOfN/yTr4r16Df+UVJfDd/ZfVepxcPA/MyW+kVtJqO+VaNVUoycoKONpY7wjoSjn+t
NPhJeP7FdaafCS8f2A8HKW25jUnVisRrLa+Pt8/iac311f0tcqULTm3Qm5+rUbylu7PjuF1Xq8XDwPzKOfy08rtNjTqc5TUu
/tPd1Xq8XDwPzDV0WtY28qvPRqRTWUo4x/0lb4uV42FlsLMuqmFlsLCKYWWwsILCxMDKIhICEghoSAhIKaEgISIpok5qEHJ+
wpHnuqmWoL2b2JE6uRhbbbb7WQos6ODNaUJXN1SoR7ZyS9x9BhGMIRhFYjFYS/4cryVttu6qXMlupLEfe/t/J1ZmiwV6qoW9
Sq+yEXL9EI1nKKtzWkzS7aklBfz/AEFce5OUnJvLbyyiiyh04udSMF2yaR9EW5JLsRwWlw5zU7aP5kX+53hKFkmSiEHzoohD
QtNxaa7VvPokJKcIyXZJZPnJ3umz5zTbaXfSjn9CUeoM4qcJRksqSw0WUB88rU3RrTpS7YScX8AGy5Q0eZ1erhYVRKa+Pb++
TWFChOVOpGcHiUWmn3M761rxubWlXj2Tin7j58dTyWuuctKltJ76Usr3P75/UVG9BOMakJQmsxksNCKIOQuqMre4nSl/q9z7
0YGze6/bbVONzFb4+rL3ew0LZl35uxTCy2FhVMLLYWVFMLLYWEUhICEgGmJGNDTCmmJGNCTIM9vSlXrwpQ7ZvB1cLC0jCMej
UXhYy4Jtmr5PW3+d1Jf/AJh/bN4ajn3fcYehWnC0PlovoVpwtD5aMx5tSueiafWrZ9aMcR973IMOV1O8ktQrK0m6NKMtlRpv
ZTxuzuPL0264mt8xnnyWUejpt3xVb5jN/wAm6crqlXq3bdeKkoxVT1kn7e33o5g7bQKPM6RRz2zzN/Hs/bAo9fQrThaHy0X0
K04Wh8tGbJCK1OuU6FrpdSpQo06dTMVGcIpNb+9f8OX6bdcVW+Yzo+VVTZ0+nD2yqr9kzlCj0dNu+KrfMZOm3fE1vmM85APo
PQrThaHy0V0K04Wh8tGchBg6FacLQ+Wjldbq1rbVKtKhVqU6aw4xhJpLcuxHYnJcqobOpQkv96S/lgazpt1xNb5jJ0264mt8
xmAoo6Lk3Uhd1K9O7jGvJJSi6i2ml7e34G96FacLQ+WjkeT9bmdXpZe6pmD+PZ++DtCDB0K04Wh8tHj1WzhHTq07SEaNWC2l
KmtltLtW7/hsynhrDWUwjgOm3XE1vmMrpl1xNb5jFqNu7S+rUPZGW73dq/Y8xoZnd3LWJXFWS9qc20zPGSlFSXtPCZrefbB+
9GbG+Llx6GFsjYWZdEYWy2BlEYWWwsIKGjGhJlQ0JMCEiKaZlo05VqsKUFmU3hGFMuN3VtasZ28lGovbhPH6gtya7i3pRoUI
Uof4wWDKcR6e1Pifpx8i/T2p8T9OPkaxwdsc7yrud1G1i/zJfwv7NZ6e1Pifpx8jo4aTb3NKnW1Cm6tzKK25OTW/3LCCuMLO
z9BaZw31JeZfoLTOG+pLzA42nB1KkYR/yk0kfQ6UFSpQpx/xhFRXwNHqljY6bZO6t6OxXjKPNy2m8PPc3g1Hp7U+J+nHyA7Y
hxPp7U+J+nHyJ6e1Pifpx8hg2fK2e+1h/wD03+xzh1Gl0IaxaO41Nc9UjNxi87OFu7se3J7PQWmcN9SXmBxZDtPQWmcN9SXm
T0FpnDfUl5jRsyZOJ9PanxP04+RPT2p8T9OPkTB22TmuVsPWtqnepJ/sa709qfE/Tj5Hr0uvLWLt0NTfPQjBygsbOHld2CjR
lHaegtM4b6kvMnoLTOG+pLzGjjaVR0q0Kkf8oSUl8D6FCanCM4vKkk0a/wBBaZw31JeZptT1C+069la29dwowS5uOxF4jjsy
1kDqiHE+ntT4n6cfInp7U+J+nHyGDYcq7bE6N1Ff5LYl7+1f3+hzpso6rXuqtOlqFRVbZzW3FxUd3flYZ0XoLTOG+pLzA4ok
ZOMk17DtPQWmcN9SXmV6C0zhvqS8xqOXUspNe0pm21nTaVnCnUtoONN+rJZbw/iahsy7y7FNhZbCwIwMtsLKikbSNvbzqKDg
qcY805TUnl7SWe3d7TVISCNsrag6yTt6sGoSag4NbbTWMLay/b7fYZLehTV1F07ebarQTjLKdNYTzjPf39xpkxJgxt406VSM
XUhKpKNLMYRWW/Xll4TTZ51bUp+sreWw6s4znNtOnFJYzh47zW1ZYWz3gdSTpxpt+rFtpf8AXjP8IsY7vuNk6KlDbhQdxUUK
S2MyeE4du558g3dODtKdSMdufNwUnn/BY3bv+95riysN5odnRubq1jOgpZjOpOW0/wDV7v4S+J2sacXvVPab2fVy92e05bkr
bbFvVuZLfN7Mfcu39/4N+RXqcFHZcIbSzvnv3bw3EUp5ispt+t3swFgarlMtqdrbRpZg25tvL2sR3Lc977dyNDVoUKHOT5na
WzTahJtYznPtz7O8vlFX53VqkU8qmlBfy/3Zqyjaq2tpXDjsbMYVZ08JtueFu9vbnuwY69OhTpVZq3lGS2Eo1E44ztZ3Z/4u
1mvIB3+k20bfR6WIKMtp5xnD3vfve/sPSePS4c3pltH8qL/VHrMqshRAPnRRWSZNCzZ8nqmxrFFeySlH9mas9elVOb1S2l+Y
l+rwQd4QohBDmeVlHFahXX+0XB/Df/Z0xqeUlHndJlJdtKSl/X9lHHFEIVEO40a66VplGbeZRWxL3o4Y3/JW62a9W1k901tR
967f2/glHTlEKAxXdCNzbVKMuyS3PufsZxVSEqdSUJrEovDX/Tujm+UdrzdeNzBerU3S9/8A8/glb4vxpmFsjYWyOiMLLbC2
VH//2Q==
""".split())

log = logging.getLogger("mock_server")


def now() -> float:
    return time.time()


def vadd(a, b):
    return [a[i] + b[i] for i in range(3)]


def vsub(a, b):
    return [a[i] - b[i] for i in range(3)]


def vscale(a, s):
    return [a[i] * s for i in range(3)]


def vdot(a, b):
    return sum(a[i] * b[i] for i in range(3))


def vcross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def vnorm(a):
    return math.sqrt(vdot(a, a))


def vunit(a):
    n = vnorm(a)
    return vscale(a, 1.0 / n) if n > 1e-12 else [0.0, 0.0, 0.0]


def rounded(v, digits=5):
    return [round(x, digits) for x in v]


class RpcError(Exception):
    def __init__(self, code, message):
        super().__init__(message)
        self.code = code
        self.message = message


class FakeRobot:
    """A PSM and a needle, just detailed enough for the page's overlays and plots."""

    def __init__(self, auto_enable: bool, outcome: str):
        self.op_state = "ENABLED" if auto_enable else "DISABLED"
        self.is_homed = auto_enable
        self.is_busy = False
        self.task_state = "IDLE"
        self.phase = "waiting for start_grasp"
        self.outcome = outcome
        self.tip = list(HOME_TIP_R_M)
        self.goal = list(HOME_TIP_R_M)
        self.jaw = 0.6
        self.jaw_goal = 0.6
        self.needle_base = [0.012, 0.025, -0.128]
        self.needle_in_jaw = False
        self.t0 = now()
        self.task_job = None
        self.busy_job = None
        self.iterations = 0
        self.broadcast = lambda message: None  # set by the server
        self.log_event = lambda level, message: None

    # --- geometry -------------------------------------------------------------------------

    def needle_center(self):
        if self.needle_in_jaw:
            return vadd(self.tip, [0.0, 0.0, -0.004])
        t = now() - self.t0
        still = self.task_state in ("APPROACHING", "GRASPING")
        wobble = 0.0 if still else 0.002
        return [self.needle_base[0] + wobble * math.sin(0.9 * t),
                self.needle_base[1] + wobble * math.cos(0.7 * t),
                self.needle_base[2]]

    def needle_arc(self):
        c = self.needle_center()
        u = vunit([1.0, 0.3, 0.0])
        v = vunit([-0.3, 1.0, 0.6])
        r = 0.012
        return [vadd(c, vadd(vscale(u, r * math.cos(th)), vscale(v, r * math.sin(th))))
                for th in (math.pi * i / 15 for i in range(16))]

    def grasp_point(self):
        return self.needle_arc()[7]

    def joints(self):
        p = self.tip
        ins = max(1e-6, vnorm(p))
        yaw = math.atan2(p[0], -p[2])
        pitch = math.asin(max(-1.0, min(1.0, -p[1] / ins)))
        t = now() - self.t0
        return [yaw, pitch, ins, 0.2 * math.sin(0.3 * t), 0.1 * math.sin(0.5 * t), 0.05 * math.cos(0.4 * t)]

    def frames(self):
        q = self.joints()
        d = vunit(self.tip)
        side = vunit(vcross(d, [0.0, 0.0, 1.0])) if abs(d[2]) < 0.999 else [1.0, 0.0, 0.0]
        wrist = vunit(vadd(d, vscale(side, math.sin(q[4]) * 2.0)))
        shaft_end = list(self.tip)
        p5 = vadd(shaft_end, vscale(wrist, 0.0091))
        jaw_tip = vadd(p5, vscale(wrist, 0.0102))
        rcm = [0.0, 0.0, 0.0]
        return [rcm, rcm, rcm, vscale(shaft_end, 0.5), shaft_end, p5, p5, jaw_tip]

    def project(self, p, side):
        """Pinhole projection into the left or right camera, or None when behind it."""
        look_at = self.needle_base
        f = vunit(vsub(look_at, CAMERA_R_M))
        r = vunit(vcross(f, [0.0, 0.0, 1.0]))
        dn = vcross(f, r)
        cam = CAMERA_R_M if side == "left" else vadd(CAMERA_R_M, vscale(r, CAMERA_BASELINE_M))
        x = vsub(p, cam)
        z = vdot(x, f)
        if z <= 1e-4:
            return None
        u = IMAGE_SIZE[0] / 2 + FOCAL_PX * vdot(x, r) / z
        v = IMAGE_SIZE[1] / 2 + FOCAL_PX * vdot(x, dn) / z
        if not (0 <= u < IMAGE_SIZE[0] and 0 <= v < IMAGE_SIZE[1]):
            return None
        return [round(u, 1), round(v, 1)]

    def needle_view(self):
        arc = self.needle_arc()
        markers = [arc[0], arc[7], arc[15]]
        seen = [True, True, True]
        if self.task_state == "GRASPING" or self.needle_in_jaw:
            seen[1] = False  # the jaw covers the middle marker
        elif random.random() < 0.05:
            seen[2] = False  # an occasional dropout
        markers_R = [rounded(m) if s else None for m, s in zip(markers, seen)]
        px = {side: [self.project(m, side) if s else None for m, s in zip(markers, seen)]
              for side in ("left", "right")}
        state = "tracked" if all(seen) else "partial"
        return state, markers_R, px, arc

    # --- world update, 50 Hz --------------------------------------------------------------

    def step(self, dt):
        self.iterations += 1
        if self.task_state == "FOLLOWING":
            self.goal = vadd(self.needle_center(), [0.0, 0.0, 0.02])
        elif self.task_state == "APPROACHING":
            self.goal = self.grasp_point()
        elif self.task_state == "RETURNING":
            self.goal = list(HOME_TIP_R_M)
        if self.op_state == "ENABLED":
            err = vsub(self.goal, self.tip)
            step = min(vnorm(err), 0.04 * dt)  # 40 mm/s speed limit
            self.tip = vadd(self.tip, vscale(vunit(err), step))
            self.jaw += max(-1.5 * dt, min(1.5 * dt, self.jaw_goal - self.jaw))

    def pbvs_error(self):
        if self.task_state not in ACTIVE_STATES:
            return [0.0, 0.0, 0.0]
        return vsub(self.goal, self.tip)

    # --- commands -------------------------------------------------------------------------

    def status(self):
        return {
            "task_state": self.task_state,
            "phase": self.phase,
            "operating_state": self.operating_state(),
            "needle": {"tracked": self.needle_view()[0] == "tracked", "position_m": rounded(self.needle_center())},
            "measured_js": {"position": rounded(self.joints())},
            "jaw": {"position": round(self.jaw, 4)},
            "backend": "mock",
            "controller": True,
        }

    def operating_state(self):
        return {"state": self.op_state, "is_homed": self.is_homed, "is_busy": self.is_busy}

    def set_task_state(self, to, reason, phase):
        frm = self.task_state
        self.task_state = to
        self.phase = phase
        self.broadcast({"type": "task_state", "from": frm, "to": to, "reason": reason, "stamp": now()})

    def finish(self, outcome, reason):
        self.broadcast({"type": "task_finished", "outcome": outcome, "reason": reason,
                        "duration_s": round(now() - self.task_started, 2), "stamp": now()})

    def start_grasp(self):
        if self.op_state != "ENABLED":
            raise RpcError(-32003, f"robot is {self.op_state}, enable it first")
        if not self.is_homed:
            raise RpcError(-32003, "robot is not homed")
        if self.is_busy:
            raise RpcError(-32002, "robot is busy")
        if self.task_state != "IDLE":
            raise RpcError(-32002, f"start_grasp needs IDLE, task is {self.task_state}")
        self.task_started = now()
        self.set_task_state("FOLLOWING", "start_grasp requested", "tracking the needle")
        self.task_job = asyncio.get_running_loop().create_task(self.run_task())
        return {"task_state": self.task_state}

    async def run_task(self):
        try:
            await asyncio.sleep(STATE_SECONDS["FOLLOWING"])
            self.set_task_state("APPROACHING", "needle still for 0.5 s", "servoing to the grasp point")
            self.log_event("info", "needle is still; approaching grasp point")
            await asyncio.sleep(STATE_SECONDS["APPROACHING"])
            self.set_task_state("GRASPING", "PBVS error below 1 mm", "closing the jaw")
            self.jaw_goal = -0.1
            await asyncio.sleep(STATE_SECONDS["GRASPING"])
            if self.outcome == "missed":
                self.jaw_goal = 0.6
                self.set_task_state("ABORTED", "jaw closed on nothing", "missed")
                self.log_event("warn", "grasp missed: needle not in the jaw")
                self.finish("missed", "jaw closed on nothing")
                return
            self.needle_in_jaw = True
            self.set_task_state("RETURNING", "jaw closed on the needle", "lifting the needle")
            await asyncio.sleep(STATE_SECONDS["RETURNING"])
            self.set_task_state("DONE", "back at the home position", "done")
            self.log_event("info", "needle grasped and returned")
            self.finish("grasped", "back at the home position")
        except asyncio.CancelledError:
            pass

    def abort(self, reason="abort requested"):
        if self.task_state not in ACTIVE_STATES:
            return {"aborted": False, "task_state": self.task_state}
        if self.task_job:
            self.task_job.cancel()
        self.goal = list(self.tip)
        self.set_task_state("ABORTED", reason, "holding")
        self.finish("aborted", reason)
        return {"aborted": True, "task_state": self.task_state}

    def reset(self):
        if self.task_state not in ("ABORTED", "DONE", "FAULT"):
            raise RpcError(-32002, f"reset needs ABORTED, DONE or FAULT, task is {self.task_state}")
        self.needle_in_jaw = False
        self.jaw_goal = 0.6
        self.goal = list(HOME_TIP_R_M)
        self.set_task_state("IDLE", "reset requested", "waiting for start_grasp")
        return {"task_state": self.task_state}

    def enable(self):
        if self.op_state == "ENABLED":
            return {"state": self.op_state}
        self.busy_for(0.3, "ENABLED", homed=None)
        return {"state": "ENABLING"}

    def disable(self):
        if self.task_state in ACTIVE_STATES:
            self.abort("robot disabled")
        self.op_state = "DISABLED"
        self.log_event("info", "robot disabled")
        return {"state": self.op_state}

    def home(self):
        if self.op_state != "ENABLED":
            raise RpcError(-32003, f"robot is {self.op_state}, enable it before homing")
        if self.task_state in ACTIVE_STATES:
            raise RpcError(-32002, f"cannot home while the task is {self.task_state}")
        self.goal = list(HOME_TIP_R_M)
        self.busy_for(1.0, "ENABLED", homed=True)
        return {"homing": True}

    def busy_for(self, seconds, then_state, homed):
        self.is_busy = True

        async def later():
            await asyncio.sleep(seconds)
            self.is_busy = False
            self.op_state = then_state
            if homed is not None:
                self.is_homed = homed
            self.log_event("info", f"robot {then_state.lower()}{', homed' if self.is_homed else ', not homed'}")

        self.busy_job = asyncio.get_running_loop().create_task(later())


class Client:
    def __init__(self, ws):
        self.ws = ws
        self.authenticated = False
        self.topics = set()
        self.rate_hz = 20.0
        self.scene_due = False


class MockServer:
    def __init__(self, args):
        self.token = args.token or secrets.token_urlsafe(16)
        self.robot = FakeRobot(args.auto_enable, args.outcome)
        self.robot.broadcast = lambda event: self.notify_all("event", event)
        self.robot.log_event = lambda level, message: self.notify_all(
            "event", {"type": "log", "level": level, "message": message, "stamp": now()})
        self.clients = set()
        self.camera = not args.no_camera
        self.chaos = args.chaos

    # --- HTTP -----------------------------------------------------------------------------

    async def process_request(self, path, headers):
        route = path.split("?", 1)[0]
        if route == "/ws":
            return None  # the WebSocket handshake goes on
        if route == "/healthz":
            return http.HTTPStatus.OK, Headers([("Content-Type", "text/plain")]), b"ok\n"
        if route == "/api/status":
            body = json.dumps(self.robot.status()).encode()
            return http.HTTPStatus.OK, Headers([("Content-Type", "application/json"), ("Cache-Control", "no-store")]), body
        if route.startswith("/vendor/"):
            root, rel = VENDOR_ROOT, route[len("/vendor/"):]
        else:
            root, rel = WEB_ROOT, ("index.html" if route == "/" else route.lstrip("/"))
        file = (root / rel).resolve()
        if (root.resolve() not in file.parents) or not file.is_file() or (
                root == WEB_ROOT and VENDOR_ROOT.resolve() in file.parents):
            return http.HTTPStatus.NOT_FOUND, Headers([("Content-Type", "text/plain")]), b"not found\n"
        ctype = mimetypes.guess_type(file.name)[0] or "application/octet-stream"
        if file.suffix in (".js", ".mjs"):
            ctype = "text/javascript"
        return http.HTTPStatus.OK, Headers([("Content-Type", ctype), ("Cache-Control", "no-store")]), file.read_bytes()

    # --- WebSocket ------------------------------------------------------------------------

    async def handle(self, ws, path=None):
        client = Client(ws)
        self.clients.add(client)
        try:
            async for text in ws:
                reply = self.dispatch(client, text)
                if reply is not None:
                    await ws.send(json.dumps(reply))
        except websockets.ConnectionClosed:
            pass
        finally:
            self.clients.discard(client)

    def dispatch(self, client, text):
        try:
            msg = json.loads(text)
        except (ValueError, TypeError):
            return {"jsonrpc": "2.0", "id": None, "error": {"code": -32700, "message": "parse error"}}
        if not isinstance(msg, dict) or msg.get("jsonrpc") != "2.0" or not isinstance(msg.get("method"), str):
            return {"jsonrpc": "2.0", "id": msg.get("id") if isinstance(msg, dict) else None,
                    "error": {"code": -32600, "message": "invalid request"}}
        rid = msg.get("id")
        try:
            params = msg.get("params", {})
            if not isinstance(params, dict):
                raise RpcError(-32602, "params must be an object")
            result = self.call(client, msg["method"], params)
        except RpcError as e:
            return None if rid is None else {"jsonrpc": "2.0", "id": rid, "error": {"code": e.code, "message": e.message}}
        return None if rid is None else {"jsonrpc": "2.0", "id": rid, "result": result}

    def call(self, client, method, params):
        robot = self.robot
        if method == "authenticate":
            if params.get("token") != self.token:
                raise RpcError(-32001, "wrong token")
            client.authenticated = True
            return {"authenticated": True, "controller": True}
        if method == "status":
            return robot.status()
        if method == "subscribe":
            topics = params.get("topics")
            rate = params.get("rate_hz", 20)
            if not isinstance(topics, list) or not all(isinstance(t, str) for t in topics):
                raise RpcError(-32602, "topics must be a list of strings")
            if not isinstance(rate, (int, float)) or not 0 < rate <= 100:
                raise RpcError(-32602, "rate_hz must be in (0, 100]")
            unknown = [t for t in topics if t != "*" and t not in TELEMETRY_TOPICS]
            if unknown:
                raise RpcError(-32602, f"unknown topics: {', '.join(unknown)}")
            client.topics |= set(TELEMETRY_TOPICS) if "*" in topics else set(topics)
            client.rate_hz = float(rate)
            client.scene_due = "scene" in client.topics
            return {"topics": sorted(client.topics), "rate_hz": client.rate_hz}
        if method == "unsubscribe":
            topics = params.get("topics")
            if not isinstance(topics, list):
                raise RpcError(-32602, "topics must be a list of strings")
            client.topics -= set(TELEMETRY_TOPICS) if "*" in topics else set(topics)
            return {"topics": sorted(client.topics)}
        if method == "abort":  # stopping needs no token: anyone watching may stop the arm
            return robot.abort()
        if method in MOTION_METHODS:
            if not client.authenticated:
                raise RpcError(-32001, "unauthorized: authenticate with the token first")
            return getattr(robot, method)()
        raise RpcError(-32601, f"method not found: {method}")

    def notify_all(self, method, params):
        message = json.dumps({"jsonrpc": "2.0", "method": method, "params": params})
        for c in list(self.clients):
            asyncio.ensure_future(self.safe_send(c, message))

    @staticmethod
    async def safe_send(client, message):
        try:
            await client.ws.send(message)
        except websockets.ConnectionClosed:
            pass

    # --- telemetry ------------------------------------------------------------------------

    def telemetry(self, topic):
        r = self.robot
        if topic == "robot":
            frames = r.frames()
            q = r.joints()
            return {"operating_state": r.operating_state(),
                    "measured_js": {"position": rounded(q)},
                    "setpoint_js": {"position": rounded(q)},
                    "jaw": {"position": round(r.jaw, 4), "setpoint": round(r.jaw_goal, 4)},
                    "tool_tip_R_m": rounded(frames[-1]),
                    "frames_R_m": [rounded(f) for f in frames],
                    "stale": False}
        if topic == "needle":
            state, markers_R, px, arc = r.needle_view()
            return {"state": state, "markers_px": px, "markers_R_m": markers_R,
                    "arc_R_m": [rounded(p) for p in arc], "position_m": rounded(r.needle_center()),
                    "latency_ms": round(random.uniform(18, 26), 1)}
        if topic == "task":
            e = r.pbvs_error()
            return {"state": r.task_state, "phase": r.phase, "pbvs_error_m": rounded(e, 6),
                    "pbvs_error_norm_m": round(vnorm(e), 6), "target_R_m": rounded(r.goal),
                    "tool_correction_m": [0.0004, -0.0002, 0.0001],
                    "needle_still": r.task_state in ("APPROACHING", "GRASPING"),
                    "grasp_point_R_m": rounded(r.grasp_point()) if r.task_state in ("APPROACHING", "GRASPING") else None}
        if topic == "timing":
            def thread(rate, compute):
                period = 1000.0 / rate
                return {"rate_hz": round(rate * random.uniform(0.98, 1.01), 2),
                        "period_ms": {"mean": round(period, 3), "std": round(period * 0.03, 3),
                                      "max": round(period * random.uniform(1.1, 1.6), 3)},
                        "compute_ms": {"mean": compute, "max": round(compute * random.uniform(1.5, 3), 3)},
                        "overruns": 0 if rate < 500 else random.randint(0, 2),
                        "iterations": int(r.iterations * rate / 50)}
            return {"threads": {"capture": thread(30, 1.2), "tracking": thread(30, 6.5),
                                "estimation": thread(30, 0.8), "task": thread(100, 0.1),
                                "control": thread(500, 0.05)},
                    "queues": {"frames": {"depth": random.randint(0, 1), "drops": 0},
                               "observations": {"depth": 0, "drops": 0},
                               "commands": {"depth": 0, "drops": 0}},
                    "glass_to_servo_ms": {"median": round(random.uniform(38, 42), 1),
                                          "p99": round(random.uniform(55, 62), 1), "count": r.iterations}}
        if topic == "camera":
            state, _, px, _ = r.needle_view()
            tool = {side: r.project(r.tip, side) for side in ("left", "right")}
            return {"width": IMAGE_SIZE[0], "height": IMAGE_SIZE[1],
                    "left_jpeg": CAMERA_JPEG_B64, "right_jpeg": CAMERA_JPEG_B64,
                    "markers_px": px, "tool_px": tool}
        if topic == "scene":
            z = -0.145
            return {"planes_R": [
                {"corners_m": [[-0.05, -0.04, z], [0.07, -0.04, z], [0.07, 0.08, z], [-0.05, 0.08, z]]},
                {"corners_m": [[-0.05, 0.08, z], [0.07, 0.08, z], [0.07, 0.09, z + 0.06], [-0.05, 0.09, z + 0.06]]}],
                "camera_R_m": list(CAMERA_R_M)}
        return {}

    async def world_loop(self):
        dt = 0.02
        while True:
            self.robot.step(dt)
            await asyncio.sleep(dt)

    async def telemetry_loop(self):
        tick = 0
        base_hz = 20.0
        while True:
            await asyncio.sleep(1.0 / base_hz)
            tick += 1
            for c in list(self.clients):
                every = max(1, round(base_hz / max(0.1, min(base_hz, c.rate_hz))))
                due = []
                if tick % every == 0:
                    due += [t for t in ("robot", "needle", "task") if t in c.topics]
                if tick % 10 == 0 and "timing" in c.topics:
                    due.append("timing")
                if self.camera and tick % 4 == 0 and "camera" in c.topics:  # 5 Hz
                    due.append("camera")
                if c.scene_due:
                    c.scene_due = False
                    due.append("scene")
                for topic in due:
                    data = self.telemetry(topic)
                    if self.chaos > 0:
                        data = garble(data, self.chaos)
                    message = json.dumps({"jsonrpc": "2.0", "method": "telemetry",
                                          "params": {"topic": topic, "stamp": now(), "data": data}})
                    await self.safe_send(c, message)


GARBAGE = (None, "garbage", -1, 1e9, True, [], {}, [None, None], [[1]], {"x": 1})
KEEP_KEYS = {"state", "task_state"}  # garbled states would only test the test, not the page


def garble(value, p):
    """A copy of a telemetry payload with fields dropped or replaced by values of the wrong type."""
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            r = random.random()
            if k in KEEP_KEYS:
                if r >= p / 2:
                    out[k] = v
            elif r < p / 2:
                continue
            elif r < p:
                out[k] = random.choice(GARBAGE)
            else:
                out[k] = garble(v, p)
        return out
    if isinstance(value, list):
        return [random.choice(GARBAGE) if random.random() < p / 3 else garble(v, p) for v in value]
    return value


async def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=8080, help="0 picks a free port")
    ap.add_argument("--token", help="default: a random one")
    ap.add_argument("--auto-enable", action="store_true", help="start ENABLED and homed")
    ap.add_argument("--outcome", choices=("grasped", "missed"), default="grasped")
    ap.add_argument("--no-camera", action="store_true", help="send no camera topic")
    ap.add_argument("--chaos", type=float, default=0.0, metavar="P",
                    help="drop or garble each telemetry field with probability P (robustness test)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)

    server = MockServer(args)
    ws_server = await websockets.serve(server.handle, args.host, args.port,
                                       process_request=server.process_request,
                                       max_size=MAX_MESSAGE_BYTES, compression=None)
    port = ws_server.sockets[0].getsockname()[1]
    print(json.dumps({"url": f"http://{args.host}:{port}/#token={server.token}", "port": port,
                      "token": server.token, "backend": "mock"}), flush=True)

    stop = asyncio.get_running_loop().create_future()
    for sig in (signal.SIGTERM, signal.SIGINT):
        asyncio.get_running_loop().add_signal_handler(sig, lambda: stop.done() or stop.set_result(None))
    jobs = [asyncio.create_task(server.world_loop()), asyncio.create_task(server.telemetry_loop())]
    await stop
    for j in jobs:
        j.cancel()
    ws_server.close()
    await ws_server.wait_closed()


if __name__ == "__main__":
    asyncio.run(main())
