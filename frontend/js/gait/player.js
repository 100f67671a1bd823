// Animation clock of one cycle: play / pause / scrub / speed, looping, with listeners.

export class Player {
  constructor(duration) {
    this.duration = duration;
    this.time = 0;
    this.speed = 1;
    this.playing = false;
    this.listeners = new Set();
    this.frame = null;
    this.lastStamp = null;
  }

  /** Call `fn(time, player)` on every change; returns an unsubscribe function. */
  subscribe(fn) {
    this.listeners.add(fn);
    fn(this.time, this);
    return () => this.listeners.delete(fn);
  }

  emit() {
    for (const fn of this.listeners) fn(this.time, this);
  }

  seek(time) {
    const d = this.duration;
    this.time = d > 0 ? Math.min(d, Math.max(0, time)) : 0;
    this.emit();
  }

  setSpeed(speed) {
    this.speed = speed;
    this.emit();
  }

  play() {
    if (this.playing) return;
    this.playing = true;
    this.lastStamp = null;
    if (this.time >= this.duration) this.time = 0;
    this.frame = requestAnimationFrame((s) => this.tick(s));
    this.emit();
  }

  pause() {
    this.playing = false;
    if (this.frame) cancelAnimationFrame(this.frame);
    this.frame = null;
    this.emit();
  }

  toggle() {
    if (this.playing) this.pause();
    else this.play();
  }

  tick(stamp) {
    if (!this.playing) return;
    if (this.lastStamp !== null) {
      const dt = Math.min(0.1, (stamp - this.lastStamp) / 1000) * this.speed;
      this.time += dt;
      if (this.time > this.duration) this.time = this.duration > 0 ? this.time % this.duration : 0;
    }
    this.lastStamp = stamp;
    this.emit();
    this.frame = requestAnimationFrame((s) => this.tick(s));
  }

  destroy() {
    this.pause();
    this.listeners.clear();
  }
}
