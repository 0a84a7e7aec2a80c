// Manual steering input: the keyboard (arrows: field direction, W/S: amplitude) and a gamepad
// through the Gamepad API (left stick: direction and amplitude; a dead-man that must be held:
// button 0 (A / cross) or the right trigger). The page samples it at 20 Hz and sends
// MANUAL_INPUT (b_gauss, direction_rad, f_hz, dead_man_held); the loop applies the [servo]
// limits and zeroes the field when the dead-man is released or the heartbeat stops.

const STEP_GAUSS = 5; // W/S step
const STICK_DEAD_ZONE = 0.15; // stick radius below which the pad asks for no field
const TRIGGER_HELD = 0.5; // right trigger pressed this far = dead-man held

// arrow key -> unit vector in image axes (x right, y down: the world frame of the dish)
const ARROWS = { ArrowRight: [1, 0], ArrowLeft: [-1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] };

export class ManualInput {
  constructor() {
    this.bMin = 0;
    this.bMax = 60;
    this.fHz = 11;
    this.keyB = 0;
    this.keyDirRad = 0;
    this.held = new Set();
    this.last = { b: 0, dirRad: 0, f: 11, deadMan: false, source: "keys" };
  }

  configure(cfg) {
    this.bMin = cfg.b_min_gauss ?? 0;
    this.bMax = cfg.b_max_gauss ?? 60;
    this.fHz = cfg.f_nominal_hz ?? 11;
  }

  // A key in manual mode; true if it was one of ours (the caller then prevents its default).
  key(ev, down) {
    if (ev.code in ARROWS) {
      if (!down) {
        // releasing keeps the direction: letting go of two keys is never quite simultaneous
        this.held.delete(ev.code);
        return true;
      }
      this.held.add(ev.code);
      let x = 0;
      let y = 0;
      for (const k of this.held) {
        x += ARROWS[k][0];
        y += ARROWS[k][1];
      }
      if (x !== 0 || y !== 0) this.keyDirRad = Math.atan2(y, x);
      return true;
    }
    if (ev.code === "KeyW" || ev.code === "KeyS") {
      if (down) {
        const up = ev.code === "KeyW";
        let b = this.keyB + (up ? STEP_GAUSS : -STEP_GAUSS);
        // the field is either off or within [b_min, b_max]: step from 0 straight to b_min
        if (up && b < this.bMin) b = this.bMin;
        if (!up && b < this.bMin) b = 0;
        this.keyB = Math.min(this.bMax, Math.max(0, b));
      }
      return true;
    }
    return false;
  }

  releaseKeys() {
    this.held.clear();
  }

  // The input now: a connected gamepad wins over the keys (and then its dead-man rules).
  sample() {
    const pads = navigator.getGamepads ? Array.from(navigator.getGamepads()) : [];
    const pad = pads.find((p) => p && p.connected);
    if (pad) {
      const ax = pad.axes[0] || 0;
      const ay = pad.axes[1] || 0; // Gamepad API: +y is stick down = image down
      const r = Math.min(1, Math.hypot(ax, ay));
      const b0 = pad.buttons[0];
      const rt = pad.buttons[7];
      const deadMan = Boolean((b0 && b0.pressed) || (rt && rt.value > TRIGGER_HELD));
      let b = 0;
      let dirRad = this.last.dirRad;
      if (r > STICK_DEAD_ZONE) {
        b = this.bMin + ((this.bMax - this.bMin) * (r - STICK_DEAD_ZONE)) / (1 - STICK_DEAD_ZONE);
        dirRad = Math.atan2(ay, ax);
      }
      this.last = { b: deadMan ? b : 0, dirRad, f: this.fHz, deadMan, source: `pad: ${pad.id}` };
    } else {
      // keys: the page being shown is the dead-man (a hidden tab gets no key presses)
      const deadMan = document.visibilityState === "visible";
      this.last = {
        b: deadMan ? this.keyB : 0,
        dirRad: this.keyDirRad,
        f: this.fHz,
        deadMan,
        source: "keys",
      };
    }
    return this.last;
  }
}
