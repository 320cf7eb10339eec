// The operator app: sign in, follow the live state over /ws, answer decisions over REST.
import { Twin3D } from "./twin3d.js";

const $ = (id) => document.getElementById(id);
const TOKEN_KEY = "apprentice.token";
const LOG_ROWS = 400;
const CHART_MAX = 200;
const COLORS = { demonstrated: "#d9534f", learned: "#1f6fa3", default: "#5f6863" };

//: A decision someone else changed is not actionable for this long (ms): nobody
//: approves what they have not had time to see.
const SETTLE_MS = 400;
//: Holding an irreversible approval this long (ms) confirms it.
const HOLD_MS = 700;
const HEARTBEAT_MS = 4000;
//: A refusal (a warning) stays on screen at least this long (ms), whatever comes next.
const WARNING_MS = 8000;

const app = {
  token: null,
  user: null,
  state: null,
  version: -1,
  boot: null,
  siteIndex: -1,
  decisionId: null,
  decisionVersion: null,
  changedAt: 0,
  changedBy: "",
  busy: false,
  click: null,
  acts: 0, // numbers the answers sent, so a late HTTP answer frees only its own wait
  settleTimer: 0,
  timings: [], // click -> next decision rendered (ms)
  http: [], // click -> HTTP answer (ms); the WebSocket often delivers the state first
  log: new Map(),
  actions: new Map(),
  logMax: 0,
  workpieces: [],
  kbSeen: -1,
  ws: null,
  retry: 500,
  lastMessage: 0,
  twin: null,
  newsSeen: 0,
  resyncs: 0,
  offline: true,
  warnedAt: 0,
};
window.apprentice = app;

// -- small helpers ------------------------------------------------------------
function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") node.className = v;
    else if (k === "text") node.textContent = v;
    else if (k === "style") node.style.cssText = v;
    else node.setAttribute(k, v === true ? "" : v);
  }
  for (const child of children) node.append(child);
  return node;
}
const fmt = (v) => (v === null || v === undefined ? "–" : (Math.round(v * 1000) / 10).toFixed(1) + " %");

async function api(path, options = {}) {
  const headers = { Authorization: `Bearer ${app.token}`, ...(options.headers || {}) };
  if (options.body !== undefined) headers["Content-Type"] = "application/json";
  const response = await fetch(path, { ...options, headers });
  let data = null;
  try { data = await response.json(); } catch { data = null; }
  return { ok: response.ok, status: response.status, data };
}

function message(text, kind = "info") {
  const m = $("message");
  m.textContent = text || "";
  m.className = `message ${kind}`;
  m.dataset.kind = kind;
  app.warnedAt = kind === "warning" ? performance.now() : 0;
  // A refusal is said at once (assertive); information waits its turn.
  m.setAttribute("aria-live", kind === "warning" || kind === "error" ? "assertive" : "polite");
  delete m.dataset.status; // a status describes the message shown, not an earlier one
}

// -- sign in ------------------------------------------------------------------------
async function signIn(token) {
  app.token = token;
  const r = await api("/api/me");
  if (!r.ok) {
    localStorage.removeItem(TOKEN_KEY);
    app.token = null;
    showLogin(r.status === 401 ? "That token is not valid." : `Sign-in failed (${r.status}).`);
    return;
  }
  localStorage.setItem(TOKEN_KEY, token);
  app.user = r.data;
  $("login").hidden = true;
  $("main").hidden = false;
  $("sign-out").hidden = false;
  $("who").textContent = `${app.user.name} · ${app.user.role}`;
  $("who").dataset.role = app.user.role;
  $("viewer-note").hidden = app.user.role !== "viewer";
  $("policy-toggle").hidden = app.user.role !== "supervisor";
  $("halt-controls").hidden = app.user.role === "viewer";
  if (!app.twin) {
    app.twin = new Twin3D($("twin"), { onPick, onHover, label: $("next-label") });
    app.twin.onScrub = (u) => { $("scrub").value = String(Math.round(u * 1000)); };
    app.twin.onXREnd = () => { document.body.dataset.xr = ""; $("enter-xr").textContent = "Immersive"; };
    app.twin.xrSupported().then((ok) => { $("enter-xr").hidden = !ok || app.user.role === "viewer"; });
  }
  connect();
  await resync();
}

function showLogin(error = "") {
  $("main").hidden = true;
  $("login").hidden = false;
  $("sign-out").hidden = true;
  $("login-error").textContent = error;
  $("token-input").focus();
}

function signOut() {
  localStorage.removeItem(TOKEN_KEY);
  if (app.ws) { app.ws.onclose = null; app.ws.close(); }
  location.reload();
}

// -- live connection ----------------------------------------------------------------
// "live" only while messages arrive: a ping every few seconds must be answered, else
// the badge says so and the page reconnects, then fetches the full state again (a
// restarted server starts its versions afresh: its boot id tells the page).
function setConn(state, text) {
  $("conn").textContent = text;
  $("conn").dataset.state = state;
  const offline = state !== "live";
  if (offline !== app.offline) {
    app.offline = offline;
    // While the connection is down the page may show an old decision: nothing on it
    // can be answered (Pause and Stop stay: they are safe and say if they failed).
    $("offline-banner").hidden = !offline || !app.user;
    setBusy(app.busy);
  }
}

async function resync() {
  const state = await api("/api/state");
  if (state.ok) {
    app.resyncs += 1;
    applyState(state.data);
  }
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  // The token goes in the Sec-WebSocket-Protocol header, never in the URL (logs, console).
  const ws = new WebSocket(`${scheme}://${location.host}/ws`, ["apprentice.v1", `apprentice.token.${app.token}`]);
  app.ws = ws;
  setConn("connecting", "connecting…");
  let beat = 0;
  ws.onopen = () => {
    app.retry = 500;
    app.lastMessage = performance.now();
    beat = setInterval(() => {
      if (performance.now() - app.lastMessage > 2.5 * HEARTBEAT_MS) {
        setConn("offline", "no answer");
        ws.close();
        return;
      }
      try { ws.send("ping"); } catch { /* closing */ }
    }, HEARTBEAT_MS);
  };
  ws.onmessage = (event) => {
    app.lastMessage = performance.now();
    const msg = JSON.parse(event.data);
    if (msg.type === "hello") {
      setConn("live", "live");
      resync();
    } else if (msg.type === "state") {
      applyState(msg);
      setConn("live", "live");
    }
  };
  ws.onclose = () => {
    clearInterval(beat);
    if (app.ws !== ws) return;
    setConn("offline", "offline — reconnecting");
    setTimeout(connect, app.retry);
    app.retry = Math.min(app.retry * 2, 8000);
  };
}

// -- state ------------------------------------------------------------------------------
function applyState(msg) {
  if (!msg || msg.type !== "state") return;
  if (msg.boot && msg.boot !== app.boot) {
    // A new server process: its versions start again; take its state as it is.
    app.boot = msg.boot;
    app.version = -1;
    app.decisionId = null;
    app.log.clear();
    app.logMax = 0;
    app.siteIndex = -1;
  }
  if (msg.version <= app.version) return;
  app.version = msg.version;
  const state = msg.state;
  const previous = app.state;
  app.state = state;
  renderHeader(state);
  renderHalt(state);
  renderDecision(state, previous);
  renderNews(state);
  renderLog(state);
  renderMetrics(state);
  renderActions(state);
  maybeRefreshKnowledge(state);
  if (!$("pane-playback").hidden && state.job.steps !== app.playbackSteps) loadPlayback();
  if (state.job.site_index !== app.siteIndex) loadSite(state.job.site_index);
  else schedule3D();
}

// The 3D view follows once the page is idle (at most 300 ms later), so the panel with
// the next decision paints first; it renders only when what it shows changed.
let pending3D = false;
function schedule3D() {
  if (pending3D || !app.twin) return;
  pending3D = true;
  const run = () => {
    pending3D = false;
    if (app.state) {
      app.twin.update(app.state);
      $("twin-summary").textContent = app.twin.summary();
    }
  };
  requestAnimationFrame(() => {
    if (window.requestIdleCallback) requestIdleCallback(run, { timeout: 300 });
    else setTimeout(run, 0);
  });
}

async function loadSite(index) {
  app.siteIndex = index;
  const [site, cell] = await Promise.all([api(`/api/site?index=${index}`), api("/api/cell")]);
  if (!app.twin) return;
  if (site.ok) app.twin.setSite(site.data);
  if (cell.ok) app.twin.setCell(cell.data);
  if (app.state) schedule3D();
}

function renderHeader(state) {
  const job = state.job;
  $("job-site").textContent = job.site;
  const p = state.progress || {};
  const sites = job.sites.length > 1 ? ` · site ${job.site_index + 1} of ${job.sites.length}` : "";
  const where = p.workpiece ? `${p.workpiece} · ${p.index} of ${p.of} · step ${p.step} of about ${p.about}` :
    `${Object.values(state.scene.targets).filter((s) => s === "built").length} of ${p.of || 0} built`;
  $("job-progress").textContent = where + sites;
  $("policy-box").hidden = false;
  $("policy-name").textContent = state.policy.mode === "ask-every-step"
    ? "every step asks a person" : `${state.policy.name}`;
  $("policy-toggle").textContent = state.policy.mode === "ask-every-step"
    ? "Auto-approve learned" : "Ask every step";
}

function renderHalt(state) {
  const halt = state.halt;
  $("halt-banner").hidden = !halt;
  document.body.dataset.halt = halt ? halt.state : "";
  if (halt) {
    const word = halt.state === "stopped" ? "STOPPED" : "Paused";
    const twin = halt.state === "stopped" ? (halt.twin_stopped ? " The twin was told to stop." : " Nothing moves: no step runs without an approval.") : "";
    $("halt-text").textContent = `${word} by ${halt.by} at ${halt.time.slice(11, 19)}: no approvals are accepted until a supervisor resumes.${twin}`;
    $("halt-banner").dataset.state = halt.state;
  }
  $("resume").hidden = !(halt && app.user && app.user.role === "supervisor");
  $("pause").disabled = !!halt;
  $("stop").disabled = !!halt && halt.state === "stopped";
}

function renderNews(state) {
  const items = (state.news || []).slice(-4);
  $("news").replaceChildren(...items.map((n) => el("li", { class: n.kind, "data-seq": String(n.seq), text: n.text })));
}

// -- decisions -----------------------------------------------------------------------------
function setBusy(busy) {
  app.busy = busy;
  const viewer = app.user && app.user.role === "viewer";
  const halted = !!(app.state && app.state.halt);
  const offline = app.offline;
  for (const b of document.querySelectorAll("button.act")) {
    b.disabled = busy || viewer || halted || offline || b.dataset.blocked === "1";
    if (viewer) b.title = "viewers cannot act";
    else if (offline) b.title = "no connection to the server";
    else if (halted) b.title = "paused: a supervisor resumes";
  }
  for (const s of document.querySelectorAll("#decision select")) s.disabled = !!(viewer || offline);
  if (!busy && !offline) refocus();
}

// Focus goes to the decision's first action, unless a person is elsewhere on purpose
// (typing, or in another part of the page): a keyboard user never starts from the top.
function refocus() {
  const a = document.activeElement;
  const lost = !a || a === document.body || a.disabled || a.closest("[hidden]") !== null || a.offsetParent === null;
  if (!lost) return;
  const target = primaryButton(app.state && app.state.decision);
  if (target && !target.disabled && app.user && app.user.role !== "viewer") target.focus({ preventScroll: true });
}

function primaryButton(d) {
  if (!d) return null;
  if (d.kind === "target") return $("confirm-target");
  if (d.kind === "plan") return $("approve-plan");
  return d.proposal ? $("approve-proposal") : $("choice-select");
}

function renderDecision(state, previous) {
  const d = state.decision;
  const panel = $("decision");
  const id = d ? d.id : null;
  const changed = id !== app.decisionId || (d && d.version !== app.decisionVersion);
  if (!changed) { setBusy(app.busy); return; }
  const own = !!app.click;
  if (!own && previous) {
    app.changedAt = performance.now();
    const last = state.actions[state.actions.length - 1];
    app.changedBy = last && app.user && last.user !== app.user.name ? last.user : "";
    // Shown on the panel, so that a person (and a test) can see when it may be answered.
    panel.dataset.settled = "0";
    clearTimeout(app.settleTimer);
    app.settleTimer = setTimeout(() => { panel.dataset.settled = "1"; }, SETTLE_MS);
  } else {
    clearTimeout(app.settleTimer);
    panel.dataset.settled = "1";
  }
  app.decisionId = id;
  app.decisionVersion = d ? d.version : null;
  panel.dataset.decisionId = id === null ? "" : String(id);
  panel.dataset.version = d ? String(d.version) : "";
  panel.dataset.kind = d ? d.kind : (state.job.done ? "done" : "");
  for (const p of ["pane-target", "pane-choose", "pane-plan", "pane-done"]) $(p).hidden = true;
  $("preview-row").hidden = true;
  $("details").hidden = !d;
  if (!d) {
    $("decision-title").textContent = state.job.done ? "Job finished" : "Working…";
    $("decision-where").textContent = "";
    if (state.job.done) $("pane-done").hidden = false;
  } else {
    const say = d.say || {};
    $("decision-title").textContent = `Next: ${say.next || d.kind}`;
    $("decision-where").textContent = say.who ? `(${say.who})` : "";
    if (d.kind === "target") renderTarget(d);
    else if (d.kind === "choose") renderChoose(d);
    else renderPlan(d);
    renderDetails(d);
  }
  noteOthers(state, previous);
  announce(state, d);
  const focusTarget = primaryButton(d);
  if (focusTarget && app.user && app.user.role !== "viewer" && !isTyping()) {
    focusTarget.focus({ preventScroll: true });
  }
  let ownAnswered = false;
  if (app.click) {
    const click = app.click;
    app.click = null;
    ownAnswered = click.decision !== id;
    // rAF then a task: measured once the frame with the new decision has been painted.
    requestAnimationFrame(() => setTimeout(() => {
      app.timings.push({ ms: performance.now() - click.t0, verb: click.verb, from: click.decision, to: id });
    }, 0));
  }
  // The decision the click answered is gone (the WebSocket often brings the next one
  // before the HTTP answer): the next one can be answered now, or a key press on it
  // would find its button disabled.
  if (ownAnswered) app.busy = false;
  setBusy(app.busy);
}

function isTyping() {
  const a = document.activeElement;
  return a && (a.id === "kb-query" || a.id === "token-input");
}

function announce(state, d) {
  const p = state.progress || {};
  const text = d ? `${$("decision-title").textContent} ${$("decision-where").textContent}. ` +
    (p.workpiece ? `${p.workpiece}, step ${p.step} of about ${p.about}.` : "") :
    (state.job.done ? "The job is finished." : "");
  $("announce").textContent = text;
}

function noteOthers(state, previous) {
  if (!previous || app.click) return;
  // A refusal stays readable: news of the change that caused it does not replace it.
  if (performance.now() - app.warnedAt < WARNING_MS) return;
  const last = state.actions[state.actions.length - 1];
  if (last && last.result === "ok" && app.user && last.user !== app.user.name) {
    const what = last.choice || last.target || "";
    message(`${last.user} took the last decision (${(last.verb || "").replaceAll("_", " ")}${what ? ": " + what : ""}).`, "info");
  } else if (!app.busy) {
    message("");
  }
}

function renderDetails(d) {
  const rows = [["decision", `${d.id} (version ${d.version})`], ["kind", d.kind], ["workpiece", d.workpiece]];
  if (d.kind !== "target") rows.push(["layer", d.layer], ["session", d.session], ["SDA", d.sda_key]);
  if (d.instance) rows.push(["instance", d.instance]);
  if (d.chosen) rows.push(["primitive", d.chosen]);
  const nodes = rows.flatMap(([k, v]) => [el("dt", { text: k }), el("dd", { text: String(v) })]);
  if (d.proposal) {
    const e = d.proposal.evidence;
    const max = Math.max(1, ...Object.values(e.counts));
    const bars = el("div", { class: "bars" }, ...Object.entries(e.counts)
      .sort((a, b) => b[1] - a[1])
      .map(([k, v]) => el("div", {}, el("i", { style: `width:${Math.round((60 * v) / max) + 4}px` }), `${k} × ${v}`)));
    nodes.push(el("dt", { text: "matched SDA" }), el("dd", { text: String(e.matched) }),
      el("dt", { text: "match" }), el("dd", { text: e.match === "fuzzy" ? `fuzzy (distance ${e.fuzzy_distance}, ${e.candidates} candidates)` : "exact" }),
      el("dt", { text: "counts" }), el("dd", {}, bars));
  }
  $("evidence").replaceChildren(...nodes);
}

function renderTarget(d) {
  $("target-name").textContent = d.workpiece;
  const select = $("target-select");
  select.replaceChildren(...d.options.map((o) => el("option", { value: o, text: o })));
  select.value = d.workpiece;
  $("pane-target").hidden = false;
}

function planWords(plan) {
  if (!plan) return "";
  const dur = plan.duration ? `${plan.duration.toFixed(1)} s` : "";
  const alt = plan.alternative ? `alternative ${plan.alternative}, ` : "";
  const c = plan.carry;
  const carry = c ? ` · carries ${c.material} ${c.level ? "level" : `tilted ${Math.round(c.tilt_deg)}° (not level)`}, ${c.height.toFixed(1)} m high` : "";
  return `${alt}${dur} on ${plan.device}${carry}`;
}

function setHold(button, irreversible) {
  button.dataset.hold = irreversible ? "1" : "0";
  button.classList.toggle("hold", !!irreversible);
}

function renderChoose(d) {
  const proposal = d.proposal;
  $("proposal-box").hidden = !proposal;
  $("ask-box").hidden = !!proposal;
  $("choose").hidden = !proposal;
  $("demonstrate").hidden = !!proposal;
  if (proposal) {
    $("proposal-primitive").textContent = proposal.primitive;
    const withPlan = !!proposal.plan;
    $("proposal-plan").textContent = withPlan ? `· plan shown: ${planWords(proposal.plan)}` : "";
    const approve = $("approve-proposal");
    approve.dataset.verb = withPlan ? "approve_with_plan" : "approve";
    approve.firstChild.textContent = proposal.irreversible ? (withPlan ? "Hold to approve and run " : "Hold to approve ") :
      (withPlan ? "Approve and run " : "Approve ");
    setHold(approve, proposal.irreversible && withPlan);
    $("proposal-irreversible").hidden = !(proposal.irreversible && withPlan);
    $("another-proposal-plan").hidden = !(withPlan && (d.verbs || []).includes("another_plan"));
    $("preview-row").hidden = !withPlan;
  }
  renderChoices(d);
  renderMaterial(d);
  updateChoiceButtons();
  $("pane-choose").hidden = false;
}

function renderChoices(d) {
  const proposal = d.proposal;
  const all = $("show-all").checked;
  const choices = (d.choices || d.options.map((o) => ({ primitive: o, ok: true, say: o })))
    .filter((c) => !proposal || c.primitive !== proposal.primitive);
  $("choice-label").firstChild.textContent = proposal ? "Choose another " : "Primitive ";
  const select = $("choice-select");
  select.replaceChildren(
    el("option", { value: "", text: proposal ? "— another primitive —" : "— pick a primitive —" }),
    ...choices.map((c) => el("option", {
      value: c.primitive, disabled: !c.ok && !all,
      "data-ok": c.ok ? "1" : "0",
      text: c.ok ? `${c.primitive} — ${c.say}` : `${c.primitive} — not now: ${c.reason}`,
    })),
  );
  select.value = "";
  const blocked = choices.filter((c) => !c.ok).length;
  $("choice-why").textContent = blocked ? `${blocked} ${blocked === 1 ? "choice does" : "choices do"} not fit the scene now${all ? " (shown anyway)" : ""}.` : "";
}

function renderMaterial(d) {
  const prompt = d.material;
  const select = $("material-select");
  if (!prompt) { $("material-row").hidden = true; return; }
  $("material-type").textContent = prompt.type ? `(${prompt.type})` : "";
  select.replaceChildren(...prompt.available.map((m) => el("option", { value: m, text: m })));
  if (prompt.default) select.value = prompt.default;
  $("material-row").hidden = !prompt.for.includes($("choice-select").value);
}

function updateChoiceButtons() {
  const d = app.state && app.state.decision;
  const choice = $("choice-select").value;
  for (const id of ["choose", "demonstrate"]) $(id).dataset.blocked = choice ? "0" : "1";
  if (d && d.material) $("material-row").hidden = !d.material.for.includes(choice);
  const option = $("choice-select").selectedOptions[0];
  const irreversible = d && d.kind === "choose" && option && /^(Nail|Screw|Cut|Drill|Caulk)/.test(choice);
  for (const id of ["choose", "demonstrate"]) setHold($(id), false);
  $("choose").title = irreversible ? "its plan is shown before anything runs" : "";
  setBusy(app.busy);
}

function pathLength(path) {
  let length = 0;
  for (let i = 1; i < path.length; i += 1) {
    length += Math.hypot(path[i][0] - path[i - 1][0], path[i][1] - path[i - 1][1], path[i][2] - path[i - 1][2]);
  }
  return length;
}

function renderPlan(d) {
  const plan = d.plan || {};
  $("plan-primitive").textContent = d.chosen;
  $("plan-summary").textContent = `· ${planWords(plan)} · ${plan.planner}` +
    (d.parameters && d.parameters.component ? ` · ${d.parameters.component}` : "");
  $("plan-irreversible").hidden = !d.irreversible;
  const approve = $("approve-plan");
  approve.firstChild.textContent = d.irreversible ? "Hold to approve plan " : "Approve plan ";
  setHold(approve, d.irreversible);
  $("cancel").firstChild.textContent = d.decided_by === "demonstrated" ? "Undo my choice " : "Cancel ";
  $("cancel").title = d.decided_by === "demonstrated" ? "Take the demonstration back: nothing runs, nothing is learned" : "Nothing runs";
  const older = d.previous_plans || [];
  $("plan-compare").hidden = older.length === 0;
  const row = (name, p, back) => el("tr", {}, el("td", { text: name }), el("td", { text: `${pathLength(p.tool_path || []).toFixed(2)} m` }),
    el("td", { text: `${(p.duration || 0).toFixed(1)} s` }), el("td", { text: String(p.waypoints) }),
    el("td", {}, ...(back ? [back] : [])));
  const back = (p) => {
    const button = el("button", { class: "small act", "data-testid": "use-plan", text: "Back to this one" });
    button.addEventListener("click", () => act("use_plan", { alternative: p.alternative }));
    return button;
  };
  $("plan-compare-body").replaceChildren(...older.map((p) => row(`previous (alternative ${p.alternative}, grey)`, p, back(p))),
    row(`shown (alternative ${plan.alternative}, purple)`, plan, null));
  $("preview-row").hidden = false;
  $("pane-plan").hidden = false;
}

// -- acting -------------------------------------------------------------------------------------
const ROUTES = { approve: "approve", approve_with_plan: "approve-with-plan", reject: "reject", demonstrate: "demonstrate", another_plan: "another-plan", use_plan: "use-plan", cancel: "cancel", reselect_target: "reselect-target" };

async function act(verb, body) {
  const d = app.state && app.state.decision;
  // A click is never dropped without a word: say why nothing was sent.
  if (!d) { message("There is no decision to answer now.", "error"); $("message").dataset.status = "none"; return; }
  if (app.busy) { message("Your last answer is still on its way to the server: wait for it.", "error"); $("message").dataset.status = "busy"; return; }
  if (app.state.halt) { message("The job is paused: a supervisor resumes it.", "error"); $("message").dataset.status = "paused"; return; }
  if (performance.now() - app.changedAt < SETTLE_MS) {
    message(`This decision just changed${app.changedBy ? ` (${app.changedBy} acted)` : ""}: look at it again before you answer.`, "error");
    $("message").dataset.status = "settle";
    return;
  }
  const pressed = app.pressed;
  app.pressed = null;
  if (pressed && performance.now() - pressed.t < 3000 && (pressed.id !== d.id || pressed.version !== d.version)) {
    message("The decision changed while you pressed: look at it again.", "error");
    $("message").dataset.status = "changed";
    return;
  }
  const t0 = performance.now();
  const seq = ++app.acts;
  app.click = { t0, decision: d.id, verb };
  setBusy(true);
  message("");
  let r;
  try {
    // The server takes an answer only for the version shown (If-Match), and an approval
    // of a motion only for the plan shown (its content hash).
    const plan = verb === "approve" && d.kind === "plan" ? d.plan : verb === "approve_with_plan" ? (d.proposal || {}).plan : null;
    const query = plan && plan.hash ? `?plan=${encodeURIComponent(plan.hash)}` : "";
    r = await api(`/api/decisions/${d.id}/${ROUTES[verb]}${query}`, {
      method: "POST", headers: { "If-Match": `"${d.version}"` }, body: body === undefined ? undefined : JSON.stringify(body),
    });
  } catch (error) {
    r = { ok: false, status: 0, data: { detail: `no connection to the server (${error})` } };
  }
  // A later answer may be on its way already (sent once the WebSocket showed the
  // next decision): only the last one sent frees the buttons.
  const last = seq === app.acts;
  if (last) setBusy(false);
  if (r.ok) {
    app.http.push({ ms: performance.now() - t0, verb });
    applyState(r.data);
  } else {
    if (last) app.click = null;
    const detail = (r.data && r.data.detail) || `refused (${r.status})`;
    const changed = r.data && r.data.changed;
    let text = typeof detail === "string" ? detail : JSON.stringify(detail);
    if (r.status === 409 && changed && changed.what) text = `Not done: ${changed.what} before your click. ${text}`;
    const prefix = r.status === 409 && !changed ? "Conflict: " : r.status === 403 ? "Not allowed: " : r.status === 423 ? "Paused: " : "";
    message(prefix + text, "warning"); // refused: nothing ran; a warning, not news
    $("message").dataset.status = String(r.status);
    if (r.status === 409) resync();
  }
}

// Irreversible primitives are confirmed by holding the button (or the A key) down.
function holdable(button, run) {
  let timer = 0;
  let started = 0;
  let suppress = 0;
  const cancel = () => {
    if (!timer) return;
    clearTimeout(timer);
    timer = 0;
    button.classList.remove("holding");
    button.style.removeProperty("--hold");
    // Held long enough though the timer is late (a busy page): that is a confirmation.
    if (performance.now() - started >= HOLD_MS) run();
    else message("Hold the button until it fills to confirm this irreversible step.", "info");
  };
  const start = () => {
    if (button.disabled || timer) return;
    started = performance.now();
    // The release of this press must not click whatever decision comes next: the
    // click that follows the release (on this button, or none) is swallowed.
    suppress = 1;
    const release = () => {
      document.removeEventListener("pointerup", release, true);
      document.removeEventListener("keyup", release, true);
      setTimeout(() => { suppress = 0; }, 0);
    };
    document.addEventListener("pointerup", release, true);
    document.addEventListener("keyup", release, true);
    button.classList.add("holding");
    button.style.setProperty("--hold", `${HOLD_MS}ms`);
    timer = setTimeout(() => {
      timer = 0;
      button.classList.remove("holding");
      run();
    }, HOLD_MS);
  };
  button.addEventListener("pointerdown", (e) => { if (button.dataset.hold === "1") { e.preventDefault(); start(); } });
  button.addEventListener("pointerup", () => { if (button.dataset.hold === "1") cancel(); });
  button.addEventListener("pointerleave", () => { if (button.dataset.hold === "1") cancel(); });
  button.addEventListener("click", (e) => {
    if (suppress) { suppress = 0; e.preventDefault(); return; }
    if (button.dataset.hold !== "1") run(); else e.preventDefault();
  });
  button.addEventListener("keydown", (e) => {
    if (button.dataset.hold === "1" && (e.key === " " || e.key === "Enter" || e.key === "a") && !e.repeat) { e.preventDefault(); start(); }
  });
  button.addEventListener("keyup", (e) => {
    if (button.dataset.hold === "1" && (e.key === " " || e.key === "Enter" || e.key === "a")) cancel();
  });
  return { start, cancel };
}

function choiceBody() {
  const choice = $("choice-select").value;
  const body = { choice };
  const d = app.state.decision;
  if (d.material && d.material.for.includes(choice) && $("material-select").value) {
    body.parameters = { component: $("material-select").value };
  }
  return body;
}

function onPick(info) {
  const text = info.family === "device" ? `${info.name} (robot)` :
    `${info.name}${info.layer ? " · " + info.layer : ""}${info.type ? " · " + info.type : ""}`;
  $("pick-info").textContent = text;
  const d = app.state && app.state.decision;
  if (d && d.material && info.layer === "material" && d.material.available.includes(info.name)) {
    $("material-select").value = info.name;
    const reach = d.material.for[0];
    if (!$("choice-select").value && [...$("choice-select").options].some((o) => o.value === reach)) {
      $("choice-select").value = reach;
      updateChoiceButtons();
    }
    message(`material ${info.name} selected`, "info");
  }
}

function onHover(info, event) {
  const label = $("hover-label");
  if (!info || !event) { label.hidden = true; return; }
  const rect = $("twin").getBoundingClientRect();
  label.hidden = false;
  label.textContent = info.family === "device" ? `${info.name} (robot)` : info.name;
  label.style.left = `${event.clientX - rect.left + 12}px`;
  label.style.top = `${event.clientY - rect.top + 12}px`;
}

async function halt(route) {
  let r;
  // A resume names the halt shown (a Stop pressed since is not resumed by this click).
  const shown = route === "resume" && app.state && app.state.halt ? { "If-Match": `"${app.state.halt.version}"` } : {};
  try { r = await api(`/api/${route}`, { method: "POST", headers: shown }); } catch (error) { r = { ok: false, status: 0, data: { detail: `no connection to the server (${error})` } }; }
  if (r.ok) applyState(r.data);
  else { message((r.data && r.data.detail) || `refused (${r.status})`, "warning"); $("message").dataset.status = String(r.status); }
}

// -- playback: what the robot did, scrubbed on a timeline -------------------------------------
async function loadPlayback() {
  app.playbackSteps = app.state ? app.state.job.steps : 0;
  const r = await api("/api/playback?limit=20000");
  if (!r.ok) { message((r.data && r.data.detail) || `playback: refused (${r.status})`, "warning"); return; }
  const atEnd = !app.playback || Number($("timeline").value) >= app.playback.entries.length - 1;
  app.playback = r.data;
  const n = r.data.entries.length;
  $("timeline").max = String(Math.max(n - 1, 0));
  $("playback-count").textContent = `${n} entries (${r.data.entries.filter((e) => e.kind === "motion").length} motions)`;
  if (atEnd) $("timeline").value = String(Math.max(n - 1, 0));
  showPlayback(Number($("timeline").value));
}

function describeEntry(e) {
  const at = (e.time || "").slice(11, 19);
  if (e.kind === "decision") return `${at} · ${e.user} ${String(e.verb || "").replaceAll("_", " ")}${e.decision ? ` decision ${e.decision}` : ""}${e.version !== undefined ? ` (version ${e.version})` : ""}: ${e.result}${e.message ? ` — ${e.message}` : ""}`;
  if (e.kind === "motion") return `${at} · step ${e.step}: ${e.primitive} on ${e.device} (${e.joint_trajectory.length} joint points, plan ${e.plan}) ${e.success ? "ran" : "failed: " + e.outcome}`;
  return `${at} · joint state after step ${e.step}`;
}

function showPlayback(index) {
  const p = app.playback;
  if (!p || !p.entries.length) { $("playback-now").textContent = "Nothing recorded yet."; return; }
  const i = Math.min(Math.max(index, 0), p.entries.length - 1);
  const entry = p.entries[i];
  $("playback-now").textContent = `${i + 1} of ${p.entries.length} · ${describeEntry(entry)}`;
  $("playback-now").dataset.seq = String(entry.seq);
  $("playback-now").dataset.kind = entry.kind;
  // The joint angles at that moment: the last joint state recorded up to it.
  let joints = null;
  for (let k = i; k >= 0 && !joints; k -= 1) if (p.entries[k].kind === "joint_state") joints = p.entries[k].devices;
  const rows = [];
  for (const [device, q] of Object.entries(joints || {})) {
    const lim = p.limits[device] || { joints: [], lower: [], upper: [] };
    q.forEach((v, j) => {
      const lo = lim.lower[j], hi = lim.upper[j];
      const share = lo !== undefined && hi > lo ? (v - lo) / (hi - lo) : null;
      const near = share !== null && (share < 0.05 || share > 0.95);
      rows.push(el("tr", { class: near ? "near-limit" : "", "data-testid": "joint-row" },
        el("td", { text: device }), el("td", { text: lim.joints[j] || `q${j}` }),
        el("td", { text: v.toFixed(3) }), el("td", { text: lo === undefined ? "–" : lo.toFixed(3) }),
        el("td", { text: hi === undefined ? "–" : hi.toFixed(3) }),
        el("td", { text: share === null ? "–" : `${Math.round(share * 100)} %${near ? " (near a limit)" : ""}` })));
    });
  }
  $("joint-body").replaceChildren(...rows);
  if (joints && app.twin && app.twin.ok) { app.twin._setJoints(joints); app.twin.requestRender(); }
}

async function downloadPlayback() {
  const response = await fetch("/api/playback.mcap", { headers: { Authorization: `Bearer ${app.token}` } });
  if (!response.ok) { message(`Download refused (${response.status}).`, "warning"); return; }
  const url = URL.createObjectURL(await response.blob());
  const a = el("a", { href: url, download: "apprentice-job.mcap" });
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10_000);
}

// -- immersive view: the controllers answer the decision shown ---------------------------------
function xrSelect(hand) {
  const d = app.state && app.state.decision;
  if (!d) return;
  app.xrSelects = (app.xrSelects || 0) + 1;
  // An irreversible step is confirmed on the screen (held), never by one trigger pull.
  const irreversible = d.kind === "plan" ? d.irreversible : !!(d.proposal && d.proposal.irreversible && d.proposal.plan);
  if (hand !== "left" && irreversible) {
    message("Irreversible: confirm it on the screen (hold the button).", "warning");
    return;
  }
  if (hand === "left") {
    if (d.kind === "plan") act("cancel");
    else if ((d.verbs || []).includes("another_plan")) act("another_plan");
    return;
  }
  if (d.kind === "target") act("approve");
  else if (d.kind === "plan") act("approve");
  else if (d.proposal) act((d.verbs || []).includes("approve_with_plan") ? "approve_with_plan" : "approve");
}

async function toggleXR() {
  if (!app.twin) return;
  if (app.twin.xrSession) { await app.twin.exitXR(); return; }
  try {
    await app.twin.enterXR({ onSelect: xrSelect });
    document.body.dataset.xr = "immersive";
    $("enter-xr").textContent = "Leave immersive";
  } catch (error) {
    message(`The immersive view did not start (${error.message || error}).`, "warning");
  }
}

// -- log ---------------------------------------------------------------------------------------
async function renderLog(state) {
  const tail = state.log;
  if (tail.length && tail[0].step > app.logMax + 1 && state.log_total > tail.length) {
    const r = await api(`/api/log?after=${app.logMax}&limit=5000`);
    if (r.ok) for (const line of r.data.lines) addLine(line);
  }
  for (const line of tail) addLine(line);
  $("log-total").textContent = String(state.log_total);
  const steps = [...app.log.keys()].sort((a, b) => b - a).slice(0, LOG_ROWS);
  const body = $("log-body");
  body.replaceChildren(...steps.map((s) => {
    const l = app.log.get(s);
    const row = el("tr", { class: l.success ? "" : "failed", "data-step": String(l.step) },
      el("td", { text: String(l.step) }),
      el("td", { text: l.workpiece }),
      el("td", { text: `${l.layer} ${l.session}` }),
      el("td", { text: l.primitive + (l.rejected ? ` (rejected ${l.proposal})` : "") }),
      el("td", { class: l.decided_by, text: l.decided_by === "default" ? "default" : `${l.decided_by} · ${l.by}` }),
      el("td", { text: l.outcome + (l.message ? `: ${l.message}` : "") }));
    return row;
  }));
}

function addLine(line) {
  app.log.set(line.step, line);
  if (line.step > app.logMax) app.logMax = line.step;
  if (app.log.size > 5000) app.log.delete(Math.min(...app.log.keys()));
}

// -- metrics --------------------------------------------------------------------------------------
async function renderMetrics(state) {
  const m = state.metrics;
  for (const k of ["steps", "demonstrated", "learned", "default", "rejected"]) $(`count-${k}`).textContent = String(m.total[k]);
  const names = { teaching_effort: "teaching effort (Eq. 4)", teaching_quality: "teaching quality (Eq. 5)", teaching_efficiency: "teaching efficiency (Eq. 6)", default_transition_quality: "default transitions (Eq. 7)" };
  $("eq-metrics").replaceChildren(...Object.entries(names).flatMap(([k, label]) => [
    el("dt", { text: label }),
    el("dd", { "data-testid": `metric-${k}`, text: k === "teaching_efficiency" ? (m.metrics[k] === null ? "–" : m.metrics[k].toFixed(2)) : fmt(m.metrics[k]) })]));
  for (const row of m.workpieces) app.workpieces[row.index] = row;
  const known = app.workpieces.filter(Boolean).length;
  if (known < m.workpiece_count) {
    const r = await api("/api/metrics");
    if (r.ok) for (const row of r.data.workpieces) app.workpieces[row.index] = row;
  }
  app.workpieces.length = m.workpiece_count;
  const table = (rows, key) => rows.map((r) => el("tr", {},
    el("td", { text: r[key] }), el("td", { text: String(r.steps) }), el("td", { text: String(r.demonstrated) }),
    el("td", { text: String(r.learned) }), el("td", { text: String(r.default) }),
    el("td", { text: fmt(r.metrics.teaching_effort) }), el("td", { text: fmt(r.metrics.teaching_quality) })));
  $("session-body").replaceChildren(...table(m.sessions, "session"));
  $("site-body").replaceChildren(...table(m.sites, "name"));
  drawCharts();
}

const SVG = "http://www.w3.org/2000/svg";
function svg(tag, attrs = {}) {
  const node = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, String(v));
  return node;
}

function drawCharts() {
  const rows = app.workpieces.filter(Boolean).slice(-CHART_MAX);
  const W = 560, H = 180, L = 34, B = 34, T = 10;
  const chart = svg("svg", { viewBox: `0 0 ${W} ${H}`, role: "img", "aria-label": "steps per workpiece" });
  const max = Math.max(1, ...rows.map((r) => r.steps));
  const bw = Math.min((W - L - 6) / Math.max(rows.length, 1), 48);
  chart.append(svg("line", { x1: L, y1: H - B, x2: W, y2: H - B, class: "axis" }), svg("line", { x1: L, y1: T, x2: L, y2: H - B, class: "axis" }));
  for (const tick of [0, Math.round(max / 2), max]) {
    const y = H - B - ((H - B - T) * tick) / max;
    const label = svg("text", { x: L - 4, y: y + 3, "text-anchor": "end" });
    label.textContent = String(tick);
    chart.append(label);
  }
  const colors = COLORS;
  rows.forEach((r, i) => {
    let y = H - B;
    for (const k of ["demonstrated", "learned", "default"]) {
      const h = ((H - B - T) * r[k]) / max;
      y -= h;
      const rect = svg("rect", { x: L + i * bw + bw * 0.12, y, width: Math.max(bw * 0.76, 0.5), height: h, fill: colors[k], "data-kind": k, "data-workpiece": r.name });
      const title = svg("title");
      title.textContent = `${r.name}: ${r[k]} ${k}`;
      rect.append(title);
      chart.append(rect);
    }
    if (rows.length <= 24) {
      const label = svg("text", { x: L + i * bw + bw / 2, y: H - B + 12, "text-anchor": "middle" });
      label.textContent = r.name.length > 10 ? r.name.slice(-10) : r.name;
      chart.append(label);
    }
  });
  const legend = [["demonstrated", 0], ["learned", 110], ["default", 200]];
  for (const [k, x] of legend) {
    chart.append(svg("rect", { x: L + x, y: H - 12, width: 10, height: 10, fill: colors[k] }));
    const t = svg("text", { x: L + x + 14, y: H - 3 });
    t.textContent = k;
    chart.append(t);
  }
  $("chart-steps").replaceChildren(chart);

  const q = svg("svg", { viewBox: `0 0 ${W} ${H}`, role: "img", "aria-label": "teaching effort and quality" });
  q.append(svg("line", { x1: L, y1: H - B, x2: W, y2: H - B, class: "axis" }), svg("line", { x1: L, y1: T, x2: L, y2: H - B, class: "axis" }));
  for (const tick of [0, 50, 100]) {
    const y = H - B - ((H - B - T) * tick) / 100;
    const label = svg("text", { x: L - 4, y: y + 3, "text-anchor": "end" });
    label.textContent = `${tick}%`;
    q.append(label);
  }
  const series = [["teaching_effort", COLORS.demonstrated, "effort"], ["teaching_quality", COLORS.learned, "quality"]];
  series.forEach(([k, color, name], s) => {
    const pts = rows.map((r, i) => [L + i * bw + bw / 2, r.metrics[k]]).filter((p) => p[1] !== null)
      .map(([x, v]) => `${x.toFixed(1)},${(H - B - (H - B - T) * v).toFixed(1)}`);
    if (pts.length) q.append(svg("polyline", { points: pts.join(" "), fill: "none", stroke: color, "stroke-width": 2 }));
    q.append(svg("rect", { x: L + s * 110, y: H - 12, width: 10, height: 10, fill: color }));
    const t = svg("text", { x: L + s * 110 + 14, y: H - 3 });
    t.textContent = name;
    q.append(t);
  });
  $("chart-quality").replaceChildren(q);
}

// -- activity -------------------------------------------------------------------------------------
function renderActions(state) {
  for (const a of state.actions) app.actions.set(a.seq, a);
  const seqs = [...app.actions.keys()].sort((x, y) => y - x);
  for (const old of seqs.slice(500)) app.actions.delete(old);
  $("actions").replaceChildren(...seqs.slice(0, 500).map((seq) => app.actions.get(seq)).map((a) => {
    const what = a.verb === "policy" ? a.policy : `${(a.verb || "").replace("_", " ")} ${a.decision ?? ""} ${a.choice || a.target || ""}`;
    const result = a.result === "ok" ? "" : ` — refused${a.status ? " (" + a.status + ")" : ""}${a.message ? ": " + a.message : ""}`;
    return el("li", { class: a.result === "ok" ? "" : "refused", text: `${a.time.slice(11, 19)} ${a.user} (${a.role}) ${what}${result}` });
  }));
}

// -- knowledge browser ---------------------------------------------------------------------------------
function knowledgeVisible() {
  return !document.querySelector('[data-pane="knowledge"]').hidden;
}

let kbTimer = 0;
function maybeRefreshKnowledge(state, force = false) {
  if (!knowledgeVisible()) return;
  if (!force && state && state.knowledge.recorded === app.kbSeen) return;
  clearTimeout(kbTimer);
  kbTimer = setTimeout(loadKnowledge, force ? 0 : 250);
}

async function loadKnowledge() {
  if (app.state) app.kbSeen = app.state.knowledge.recorded;
  const params = new URLSearchParams();
  if ($("kb-session").value) params.set("session", $("kb-session").value);
  if ($("kb-query").value) params.set("q", $("kb-query").value);
  const r = await api(`/api/knowledge?${params}`);
  if (!r.ok) return;
  const k = r.data;
  $("kb-summary").textContent = `${k.keys} SDA keys in ${k.location}; ${k.matched} entries match`;
  const current = $("kb-session").value;
  $("kb-session").replaceChildren(el("option", { value: "", text: "all sessions" }),
    ...k.sessions.map((s) => el("option", { value: s.session, text: s.session })));
  $("kb-session").value = current;
  $("kb-sessions-body").replaceChildren(...k.sessions.map((s) => el("tr", {},
    el("td", { text: s.session }), el("td", { text: String(s.sdas) }), el("td", { text: String(s.entries) }), el("td", { text: String(s.count) }))));
  $("kb-coworkers-body").replaceChildren(...k.coworkers.map((c) => el("tr", {},
    el("td", { text: c.name }), el("td", { text: String(c.demonstrated) }), el("td", { text: String(c.learned) }), el("td", { text: String(c.total) }))));
  const supervisor = app.user && app.user.role === "supervisor";
  $("kb-entries-body").replaceChildren(...k.entries.map((e) => el("tr", { "data-sda": e.sda, "data-primitive": e.primitive },
    el("td", { text: e.session }), el("td", { text: e.sda, title: e.methods || "" }), el("td", { text: e.primitive }),
    el("td", { text: String(e.count) }),
    el("td", { text: Object.entries(e.taught_by).map(([n, c]) => `${n} ×${c}`).join(", ") }),
    el("td", {}, ...(supervisor ? forgetButtons(e) : [])))));
}

// Two clicks to forget: the first arms the button, the second (within 4 s) forgets.
function forgetButton(label, testid, body, what) {
  const button = el("button", { class: "small danger", "data-testid": testid, text: label, "aria-label": `${label}: ${what}` });
  let armed = 0;
  button.addEventListener("click", async () => {
    if (!armed) {
      armed = setTimeout(() => { armed = 0; button.textContent = label; }, 4000);
      button.textContent = "Really forget?";
      return;
    }
    clearTimeout(armed);
    armed = 0;
    const r = await api("/api/knowledge/forget", { method: "POST", body: JSON.stringify(body) });
    message(r.ok ? `Forgot ${what} (${r.data.removed} counts).` : (r.data && r.data.detail) || `refused (${r.status})`, r.ok ? "info" : "error");
    maybeRefreshKnowledge(app.state, true);
  });
  return button;
}

function forgetButtons(e) {
  const base = { session: e.session, sda: e.sda, primitive: e.primitive };
  const buttons = [forgetButton("Forget", "forget", base, `${e.primitive} under ${e.session} ${e.sda}`)];
  for (const name of Object.keys(e.taught_by)) {
    if (Object.keys(e.taught_by).length < 2) break;
    buttons.push(forgetButton(`Forget ${name}'s`, `forget-${name}`, { ...base, coworker: name }, `what ${name} taught: ${e.primitive}`));
  }
  return buttons;
}

// -- wiring ----------------------------------------------------------------------------------------------
function selectTab(tab, focus = false) {
  for (const t of document.querySelectorAll(".tab")) {
    const on = t === tab;
    t.setAttribute("aria-selected", String(on));
    t.tabIndex = on ? 0 : -1;
  }
  for (const pane of document.querySelectorAll(".tabpane")) pane.hidden = pane.dataset.pane !== tab.dataset.tab;
  if (focus) tab.focus();
  if (tab.dataset.tab === "knowledge") maybeRefreshKnowledge(app.state, true);
  if (tab.dataset.tab === "playback") loadPlayback();
  else if (app.twin && app.twin.ok && app.playback) { app.twin.stateKey = null; schedule3D(); } // live joints again
}

// A shortcut whose button is disabled says why, as the button's tooltip does.
function unavailable(button) {
  const why = app.busy ? "your last answer is still on its way to the server" : button.title || "it is not available for this decision";
  message(`${button.textContent.trim()}: not now (${why}).`, "error");
  $("message").dataset.status = app.busy ? "busy" : "disabled";
}

function shortcut(e) {
  if (e.ctrlKey || e.metaKey || e.altKey) return;
  const a = document.activeElement;
  const typing = a && (a.tagName === "INPUT" || a.tagName === "TEXTAREA" || a.tagName === "SELECT");
  const d = app.state && app.state.decision;
  if (e.key === "Escape") {
    if (typing) { a.blur(); primaryButton(d)?.focus(); return; }
    if (d && d.kind === "plan") {
      e.preventDefault();
      if ($("cancel").disabled) unavailable($("cancel"));
      else act("cancel");
    }
    return;
  }
  if (typing || !d || e.repeat) return;
  const key = e.key.toLowerCase();
  if (key === "a") {
    const button = primaryButton(d);
    if (!button || button.tagName !== "BUTTON") return;
    e.preventDefault();
    if (button.disabled) { unavailable(button); return; }
    if (button.dataset.hold === "1") { button.focus(); holds.get(button)?.start(); }
    else button.click();
  } else if (key === "c" && d.kind === "choose") {
    e.preventDefault();
    $("choice-select").focus();
  } else if (key === "p" && (d.kind === "plan" || (d.verbs || []).includes("another_plan"))) {
    e.preventDefault();
    const button = d.kind === "plan" ? $("another-plan") : $("another-proposal-plan");
    if (button.disabled) unavailable(button);
    else act("another_plan");
  }
}

const holds = new Map();

function wire() {
  $("login-form").addEventListener("submit", (e) => {
    e.preventDefault();
    const token = $("token-input").value.trim();
    if (token) signIn(token);
  });
  $("sign-out").addEventListener("click", signOut);
  $("confirm-target").addEventListener("click", () => act("approve"));
  $("reselect-target").addEventListener("click", () => act("reselect_target", { target: $("target-select").value }));
  holds.set($("approve-proposal"), holdable($("approve-proposal"), () => act($("approve-proposal").dataset.verb || "approve")));
  holds.set($("approve-plan"), holdable($("approve-plan"), () => act("approve")));
  $("another-plan").addEventListener("click", () => act("another_plan"));
  $("another-proposal-plan").addEventListener("click", () => act("another_plan"));
  $("cancel").addEventListener("click", () => act("cancel"));
  $("choose").addEventListener("click", () => act("demonstrate", choiceBody()));
  $("demonstrate").addEventListener("click", () => act("demonstrate", choiceBody()));
  $("choice-select").addEventListener("change", updateChoiceButtons);
  $("show-all").addEventListener("change", () => {
    const d = app.state && app.state.decision;
    if (d && d.kind === "choose") { renderChoices(d); updateChoiceButtons(); }
  });
  $("replay").addEventListener("click", () => app.twin && app.twin.replay());
  $("scrub").addEventListener("input", () => app.twin && app.twin.scrub(Number($("scrub").value) / 1000));
  for (const b of document.querySelectorAll("[data-view]")) {
    b.addEventListener("click", () => app.twin && app.twin.view(b.dataset.view === "reset" ? "cell" : b.dataset.view));
  }
  $("pause").addEventListener("click", () => halt("pause"));
  $("stop").addEventListener("click", () => halt("stop"));
  $("resume").addEventListener("click", () => halt("resume"));
  $("policy-toggle").addEventListener("click", async () => {
    const mode = app.state && app.state.policy.mode === "ask-every-step" ? "auto-approval" : "ask-every-step";
    const r = await api("/api/policy", { method: "PUT", body: JSON.stringify({ mode }) });
    if (r.ok) applyState(r.data);
    else message((r.data && r.data.detail) || `refused (${r.status})`, "error");
  });
  const tabs = [...document.querySelectorAll(".tab")];
  for (const tab of tabs) {
    tab.addEventListener("click", () => selectTab(tab));
    tab.addEventListener("keydown", (e) => {
      const i = tabs.indexOf(tab);
      if (e.key === "ArrowRight") selectTab(tabs[(i + 1) % tabs.length], true);
      else if (e.key === "ArrowLeft") selectTab(tabs[(i + tabs.length - 1) % tabs.length], true);
      else return;
      e.preventDefault();
    });
  }
  document.addEventListener("keydown", shortcut);
  // What was on screen when a button went down is what its click answers.
  const remember = () => {
    const d = app.state && app.state.decision;
    app.pressed = d ? { id: d.id, version: d.version, t: performance.now() } : null;
  };
  $("decision").addEventListener("pointerdown", remember, true);
  $("decision").addEventListener("keydown", (e) => { if (e.key === "Enter" || e.key === " ") remember(); }, true);
  $("kb-refresh").addEventListener("click", () => maybeRefreshKnowledge(app.state, true));
  $("enter-xr").addEventListener("click", toggleXR);
  $("timeline").addEventListener("input", () => showPlayback(Number($("timeline").value)));
  $("playback-refresh").addEventListener("click", loadPlayback);
  $("playback-download").addEventListener("click", downloadPlayback);
  $("kb-session").addEventListener("change", () => maybeRefreshKnowledge(app.state, true));
  $("kb-query").addEventListener("input", () => maybeRefreshKnowledge(app.state, true));
}

wire();
const fromHash = new URLSearchParams(location.hash.slice(1)).get("token");
if (fromHash) history.replaceState(null, "", location.pathname);
const saved = fromHash || localStorage.getItem(TOKEN_KEY);
if (saved) signIn(saved);
else showLogin();
