// The websocket to the console server (docs/console_protocol.md): JSON text frames both ways,
// JPEG frames as binary (16-byte header: u64 LE frame_seq, u64 LE t_ns, then the JPEG).
// Every command carries a seq; the server (or the loop through it) answers each with an ack.

export class Connection {
  constructor(handlers) {
    this.h = handlers; // {hello, tick, path, ack, event, frame, open, close}
    this.seq = 0;
    this.ws = null;
    this.backoffMs = 250;
    this.pending = new Map(); // seq -> {kind, sentMs}
  }

  connect() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    // the token (a non-loopback bind) rides on the page's cookie; pass it on if in the URL too
    const token = new URLSearchParams(location.search).get("token");
    const url = `${proto}//${location.host}/ws` + (token ? `?token=${encodeURIComponent(token)}` : "");
    const ws = new WebSocket(url);
    ws.binaryType = "arraybuffer";
    this.ws = ws;
    ws.onopen = () => {
      this.backoffMs = 250;
      this.h.open?.();
    };
    ws.onclose = () => {
      this.ws = null;
      this.h.close?.();
      // reconnect with backoff: a restarted server finds the page again
      setTimeout(() => this.connect(), this.backoffMs);
      this.backoffMs = Math.min(4000, this.backoffMs * 2);
    };
    ws.onmessage = (ev) => this._onMessage(ev.data);
  }

  _onMessage(data) {
    if (data instanceof ArrayBuffer) {
      if (data.byteLength <= 16) return;
      const dv = new DataView(data);
      const frameSeq = Number(dv.getBigUint64(0, true));
      const tNs = Number(dv.getBigUint64(8, true));
      this.h.frame?.(frameSeq, tNs, new Blob([new Uint8Array(data, 16)], { type: "image/jpeg" }));
      return;
    }
    let msg;
    try {
      msg = JSON.parse(data);
    } catch {
      return;
    }
    if (msg.type === "ack") {
      const p = this.pending.get(msg.seq);
      this.pending.delete(msg.seq);
      msg.kind = p ? p.kind : "?";
      msg.rttMs = p ? performance.now() - p.sentMs : NaN;
    }
    this.h[msg.type]?.(msg);
  }

  get open() {
    return this.ws !== null && this.ws.readyState === WebSocket.OPEN;
  }

  // Send one command; returns its seq (0 when not connected: nothing was sent).
  send(kind, { args = [], name = "", points_px = null, text = null } = {}) {
    if (!this.open) return 0;
    const seq = ++this.seq;
    const msg = { type: "cmd", seq, kind, args, name };
    if (points_px) msg.points_px = points_px;
    if (text !== null) msg.text = text;
    this.pending.set(seq, { kind, sentMs: performance.now() });
    // a command never answered (server restarted) must not grow the table without end
    if (this.pending.size > 1000) this.pending.delete(this.pending.keys().next().value);
    this.ws.send(JSON.stringify(msg));
    return seq;
  }
}
