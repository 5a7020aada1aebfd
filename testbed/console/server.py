"""The console's web server (Starlette on uvicorn, 127.0.0.1 only).

Routes::

    GET  /                   the page (static/index.html; uPlot vendored in static/vendor/uplot)
    GET  /api/meta           enum names (satellite modes, thruster states), actions, live or replay
    GET  /api/history        every view record so far (feed.py), in arrival order
    GET  /api/actions        the operator actions so far, with their results
    WS   /ws                 {"type": "hello", meta, history} then {"type": "recs", "recs": [...]}
    POST /api/action/{name}  an operator action (actions.py); header X-Console-Token: the run's token

An action with a missing or wrong token is answered 403; a bad parameter 400; in a
replay (no token, nothing to act on) 409. Every action, refused or not, is recorded with its result on
``tfr/console/action`` (so the run's timeline.jsonl holds it) and in the page.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import os
import secrets
import time
from contextlib import asynccontextmanager
from pathlib import Path
from urllib.parse import urlsplit

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from protocol.bus import KEY_CONSOLE_ACTION
from testbed.console import actions as act
from testbed.console.feed import Feed, finite

STATIC = Path(__file__).resolve().parent / "static"
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")
CONFIRM_TIMEOUT_S = 3.0
"""Wall time an action waits for its confirming reply before it is reported as "timeout" [s]."""


def meta(replay: bool, title: str) -> dict:
    """What the page needs to name things; enum names come from the dialect (protocol/tfr.xml)."""
    from protocol.mavlink import dialect

    enums = dialect().enums

    def names(enum: str) -> dict[int, str]:
        # entry names without their common prefix: TFR_SAT_MODE_MPC -> MPC, TFR_THRUSTER_OK -> OK
        ent = {int(v): e.name for v, e in enums[enum].items() if not e.name.endswith("_ENUM_END")}
        pre = os.path.commonprefix(list(ent.values()))
        pre = pre[: pre.rfind("_") + 1]
        return {v: n[len(pre):] for v, n in ent.items()}

    from sim_plant.thrusters import FailureMode

    return {"replay": replay, "title": title, "sat_modes": names("TFR_SAT_MODE"),
            "thruster_states": names("TFR_THRUSTER_STATE"), "failure_modes": [m.value for m in FailureMode],
            "controllers": list(act.CONTROLLERS), "actions": list(act.ACTIONS),
            "confirm_timeout_s": CONFIRM_TIMEOUT_S}


class Console:
    """One console: its feed, its token (None in a replay), and the bus it acts on (None in a replay).

    bus : object with ``put(key, dict)`` (a Zenoh session wrapper) or None.
    connect : Zenoh endpoints to subscribe on at start-up (live); the session is opened
    and closed by the app's lifespan.
    """

    def __init__(self, feed: Feed, token: str | None, connect: list[str] | None = None, title: str = "",
                 replay: bool = False, on_ready=None):
        self.feed, self.token, self.connect = feed, token, list(connect or [])
        self.replay, self.title, self.on_ready = replay, title, on_ready
        self.id = secrets.token_hex(4)
        self.bus = None
        self.actions: list[dict] = []
        self.t0 = time.monotonic()

    # ------------------------------------------------------------ the bus
    def open_bus(self) -> None:
        if not self.connect:
            return
        from protocol.bus import open_zenoh

        z = open_zenoh(self.connect)
        feed, me = self.feed, self.id

        def on_sample(sample):
            key = str(sample.key_expr)
            try:
                d = json.loads(sample.payload.to_bytes())
            except ValueError:
                return
            if key == KEY_CONSOLE_ACTION and isinstance(d, dict) and d.get("console") == me:
                return  # our own record, already in the feed
            feed.push(key, d, round(time.monotonic() - self.t0, 4))

        self.bus = _ZenohBus(z, z.declare_subscriber("tfr/**", on_sample))

    def close_bus(self) -> None:
        if self.bus is not None:
            self.bus.close()
            self.bus = None

    # ------------------------------------------------------------ actions
    def _record(self, rec: dict) -> dict:
        rec = finite({**rec, "console": self.id, "t": self.feed.vm.t_now})  # JSON without NaN
        self.actions.append(rec)
        if self.bus is not None:
            self.bus.put(KEY_CONSOLE_ACTION, rec)
        self.feed.push(KEY_CONSOLE_ACTION, rec, round(time.monotonic() - self.t0, 4))
        return rec

    def token_ok(self, request: Request) -> tuple[bool, str]:
        given = request.headers.get("x-console-token")
        if given is None:
            auth = request.headers.get("authorization", "")
            given = auth[7:] if auth.lower().startswith("bearer ") else None
        if not given:
            return False, "missing token"
        if self.token is None or not hmac.compare_digest(given.encode(), self.token.encode()):
            return False, "wrong token"
        return True, ""

    async def act(self, request: Request) -> JSONResponse:
        name = request.path_params["name"]
        client = request.client.host if request.client else "?"
        body = await request.body()
        try:
            params = json.loads(body) if body.strip() else {}
        except ValueError:
            params = None  # refused below (after the token check), as "not JSON"
        base = {"action": name, "params": params if isinstance(params, dict) else None, "client": client}
        if self.replay:
            rec = self._record({**base, "status": "refused", "result": "replay: there is no live run to act on"})
            return JSONResponse(rec, status_code=409)
        ok, why = self.token_ok(request)
        if not ok:
            rec = self._record({**base, "status": "forbidden", "result": f"403 forbidden: {why}"})
            return JSONResponse(rec, status_code=403)
        aid = secrets.token_hex(6)
        try:
            if params is None:
                raise ValueError("the request body is not JSON (a JSON object of parameters, or empty)")
            out = act.build(name, params, aid)
        except ValueError as e:
            rec = self._record({**base, "id": aid, "status": "bad-request", "result": str(e)})
            return JSONResponse(rec, status_code=400)
        if self.bus is None:
            rec = self._record({**base, "id": aid, "status": "refused", "result": "no bus connection"})
            return JSONResponse(rec, status_code=503)
        fut = self.feed.wait_for(out.confirms)
        fut2 = self.feed.wait_for(out.followup) if out.followup else None
        t0 = time.monotonic()
        self.bus.put(out.key, out.payload)
        reply = await self._await(fut)
        if reply is None:
            status = "timeout"
            text = f"no confirmation on the bus within {CONFIRM_TIMEOUT_S:g} s (is the run still going?)"
        else:
            status, text = act.verdict(reply)
        if fut2 is not None:
            if status == "done":
                reply2 = await self._await(fut2)
                status, text2 = act.followup_verdict(reply2)
                text = f"{text}; {text2}"
                reply = reply2 or reply
            else:
                self.feed.forget(fut2)
        rec = self._record({**base, "id": aid, "sent": out.key, "status": status, "result": text,
                            "latency_ms": round((time.monotonic() - t0) * 1e3, 1),
                            "t_effect": None if reply is None else reply.get("ts")})
        return JSONResponse(rec)


    async def _await(self, fut):
        try:
            return await asyncio.wait_for(fut, CONFIRM_TIMEOUT_S)
        except TimeoutError:
            self.feed.forget(fut)
            return None


class _ZenohBus:
    def __init__(self, session, sub):
        self.z, self.sub = session, sub

    def put(self, key: str, obj: dict) -> None:
        from protocol.bus import put_json

        put_json(self.z, key, obj)

    def close(self) -> None:
        self.sub.undeclare()
        self.z.close()


def create_app(console: Console) -> Starlette:
    """The ASGI app of ``console`` (the lifespan opens and closes its Zenoh session)."""

    @asynccontextmanager
    async def lifespan(app):
        console.feed.attach(asyncio.get_running_loop())
        await asyncio.to_thread(console.open_bus)
        if console.on_ready:
            console.on_ready()
        try:
            yield
        finally:
            await asyncio.to_thread(console.close_bus)

    async def index(request):
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def api_meta(request):
        return JSONResponse(meta(console.replay, console.title))

    async def api_history(request):
        return JSONResponse(console.feed.records)

    async def api_actions(request):
        return JSONResponse(console.actions)

    async def ws(websocket: WebSocket):
        # the feed is read-only but still the run's telemetry: no page from another site reads it
        origin = websocket.headers.get("origin")
        if origin and urlsplit(origin).hostname not in LOOPBACK_NAMES:
            await websocket.close(code=1008)
            return
        await websocket.accept()
        q: asyncio.Queue = asyncio.Queue()
        feed = console.feed
        history = list(feed.records)  # snapshot and subscription in one loop step: nothing lost or doubled
        feed.clients.add(q)
        recv = get = None
        try:
            await websocket.send_text(json.dumps({"type": "hello", "meta": meta(console.replay, console.title),
                                                  "history": history}))
            recv = asyncio.ensure_future(websocket.receive_text())
            while True:
                get = asyncio.ensure_future(q.get())
                done, _ = await asyncio.wait({get, recv}, return_when=asyncio.FIRST_COMPLETED)
                if recv in done:
                    get.cancel()
                    recv.result()  # raises WebSocketDisconnect when the page went away
                    recv = asyncio.ensure_future(websocket.receive_text())
                    continue
                batch = [get.result()]
                while not q.empty() and len(batch) < 1000:
                    batch.append(q.get_nowait())
                await websocket.send_text(json.dumps({"type": "recs", "recs": batch}))
                await asyncio.sleep(0.05)  # at most ~20 messages a second per page
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            feed.clients.discard(q)
            for task in (recv, get):
                if task is not None:
                    task.cancel()

    routes = [Route("/", index), Route("/api/meta", api_meta), Route("/api/history", api_history),
              Route("/api/actions", api_actions), Route("/api/action/{name}", console.act, methods=["POST"]),
              WebSocketRoute("/ws", ws), Mount("/static", StaticFiles(directory=STATIC), name="static")]
    return Starlette(routes=routes, lifespan=lifespan)
