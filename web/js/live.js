// Live updates: one EventSource on /api/events for the whole page. Views subscribe and refetch
// what an event touches; while the stream is down they are polled instead, so a proxy that drops
// SSE, or a restarting server, costs freshness but never correctness.

import { eventsUrl } from "./api.js";

const EVENT_TYPES = ["run_status", "episode_ended", "reset_due", "reset_acknowledged", "evaluation",
  "long_horizon", "checkpoint", "pretrained", "progress", "run_deleted",
  "robot_link", "robot_lost", "robot_back", "episode_aborted"]; // a robot run's (app/robot)
const POLL_MS = 2000; // while the stream is down
const SAFETY_MS = 15000; // even while live, in case an event was missed
const RETRY_MS = 3000;

const subscribers = new Set();
const stateListeners = new Set();
let state = "connecting";
let source = null;
let pollTimer = null;

function setState(next) {
  if (state === next) return;
  state = next;
  for (const fn of stateListeners) fn(state);
  schedulePolling();
}

function deliver(event) {
  for (const fn of subscribers) fn(event);
}

function schedulePolling() {
  clearInterval(pollTimer);
  pollTimer = setInterval(() => deliver({ type: "poll" }), state === "live" ? SAFETY_MS : POLL_MS);
}

function onMessage(message) {
  let data = {};
  try {
    data = JSON.parse(message.data);
  } catch {
    return; // a keep-alive comment or a malformed line: nothing to refresh
  }
  deliver({ ...data, type: message.type === "message" ? data.type ?? "message" : message.type });
}

function connect() {
  source?.close();
  source = new EventSource(eventsUrl());
  source.onopen = () => setState("live");
  source.onmessage = onMessage;
  for (const type of EVENT_TYPES) source.addEventListener(type, onMessage);
  source.onerror = () => {
    setState("polling");
    if (source.readyState === EventSource.CLOSED) setTimeout(connect, RETRY_MS);
  };
}

/** Call fn(event) for every server event, and for {type: "poll"} on the polling clock. */
export function subscribe(fn) {
  subscribers.add(fn);
  return () => subscribers.delete(fn);
}

/** Call fn("connecting" | "live" | "polling") now and whenever the stream's state changes. */
export function onConnectionState(fn) {
  stateListeners.add(fn);
  fn(state);
}

export function start() {
  if (typeof EventSource === "undefined") setState("polling");
  else connect();
  schedulePolling();
}

/** Wrap fn so that bursts of calls (a fast run ends many episodes a second) run it at most once
 *  per `ms`, always including a final call after the burst. */
export function throttle(fn, ms) {
  let pending = false;
  let last = 0;
  const run = () => {
    pending = false;
    last = Date.now();
    fn();
  };
  return () => {
    if (pending) return;
    pending = true;
    setTimeout(run, Math.max(0, ms - (Date.now() - last)));
  };
}
