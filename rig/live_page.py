"""The page ``rig camera live`` serves: the live frame, the sharpness figure with its history
and peak, the exposure histogram with its axes and saturation marker, the frame rate, the
camera's identity and settings, and for a camera whose settings can be changed (GenICam)
the controls that change them. Every change is a POST carrying the run's token."""

from __future__ import annotations

import html

REFRESH_MS = 300

_PAGE = """<!doctype html>
<html><head><meta charset="utf-8"><title>rig camera live</title>
<meta name="rig-token" content="TOKEN">
<style>
body { font-family: sans-serif; margin: 1em; background: #fafafa; color: #222; }
#frame { width: 60vw; max-height: 90vh; object-fit: contain; border: 1px solid #888; image-rendering: pixelated; }
.side { display: inline-block; vertical-align: top; margin-left: 1em; width: 400px; }
.figure { font-size: 2em; font-weight: bold; }
canvas { border: 1px solid #888; background: white; }
fieldset { margin-top: 0.6em; border: 1px solid #bbb; }
label { display: inline-block; width: 8em; }
input { width: 7em; }
input.region { width: 3.6em; }
#message { min-height: 1.2em; }
#message.refused { color: #a00; }
.small { font-size: 0.85em; color: #555; }
</style></head>
<body data-updates="0" data-settings-applied="0">
<img id="frame" alt="live frame">
<div class="side">
<p id="identity" class="small">-</p>
<p>Sharpness <span class="figure" id="sharpness">-</span> <span id="peak" class="small"></span><br>
<span class="small">focus until it peaks (the variance of the image's Laplacian)</span></p>
<canvas id="history" width="400" height="90"></canvas>
<p>Mean level <span id="mean">-</span> %, saturated <span id="saturated">-</span> %, <span id="fps">-</span> frames/s</p>
<canvas id="histogram" width="400" height="150"></canvas>
<p id="status">connecting...</p>
<fieldset id="controls" hidden>
<legend>Camera settings</legend>
<div><label for="exposure_us">exposure (us)</label><input id="exposure_us" type="number" step="any">
<span id="exposure_bounds" class="small"></span></div>
<div><label for="gain_db">gain (dB)</label><input id="gain_db" type="number" step="any">
<span id="gain_bounds" class="small"></span></div>
<div><label for="pixel_format">pixel format</label><select id="pixel_format"></select></div>
<div><label>region x y w h</label><input id="region_x" class="region" type="number"><input id="region_y" class="region" type="number"><input id="region_w" class="region" type="number"><input id="region_h" class="region" type="number"></div>
<div><span id="region_bounds" class="small"></span></div>
<button id="apply">Apply</button>
<p id="message"></p>
</fieldset>
</div>
<script>
const body = document.body;
const token = document.querySelector('meta[name="rig-token"]').content;
const history = [];
let settings = null;

function drawHistory(values) {
  const canvas = document.getElementById("history"), pen = canvas.getContext("2d");
  pen.clearRect(0, 0, canvas.width, canvas.height);
  if (!values.length) return;
  const most = Math.max(...values, 1e-9), step = canvas.width / Math.max(values.length - 1, 1);
  pen.strokeStyle = "#336"; pen.beginPath();
  values.forEach((v, i) => { const y = canvas.height - 8 - (canvas.height - 16) * v / most; i ? pen.lineTo(i * step, y) : pen.moveTo(0, y); });
  pen.stroke();
  const peak = values.indexOf(Math.max(...values));
  const py = canvas.height - 8 - (canvas.height - 16) * values[peak] / most;
  pen.fillStyle = "#c00"; pen.beginPath(); pen.arc(peak * step, py, 4, 0, 2 * Math.PI); pen.fill();
  pen.fillStyle = "#555"; pen.font = "10px sans-serif"; pen.fillText("sharpness, last " + values.length + " frames; red: the peak", 4, 10);
}

function drawHistogram(counts, saturated) {
  const canvas = document.getElementById("histogram"), pen = canvas.getContext("2d");
  const left = 34, bottom = 26, width = canvas.width - left - 6, height = canvas.height - bottom - 8;
  pen.clearRect(0, 0, canvas.width, canvas.height);
  const most = Math.max(...counts, 1), bar = width / counts.length;
  counts.forEach((count, bin) => {
    const h = height * count / most;
    pen.fillStyle = bin === counts.length - 1 && count > 0 ? "#c00" : "#336";
    pen.fillRect(left + bin * bar, 8 + height - h, Math.max(bar - 1, 1), h);
  });
  pen.strokeStyle = "#222"; pen.beginPath(); pen.moveTo(left, 8); pen.lineTo(left, 8 + height); pen.lineTo(left + width, 8 + height); pen.stroke();
  pen.fillStyle = "#222"; pen.font = "10px sans-serif";
  [0, 25, 50, 75, 100].forEach(p => {
    const label = p + "%", x = left + width * p / 100, w = pen.measureText(label).width;
    pen.fillText(label, Math.min(Math.max(x - w / 2, 0), canvas.width - w - 1), canvas.height - 11);
  });
  pen.fillText(String(most), 2, 14); pen.fillText("0", 24, 8 + height);
  pen.strokeStyle = "#c00"; pen.setLineDash([4, 3]); pen.beginPath();
  pen.moveTo(left + width * 0.999, 8); pen.lineTo(left + width * 0.999, 8 + height); pen.stroke(); pen.setLineDash([]);
  pen.fillStyle = "#c00"; pen.fillText("saturation", left + width - 54, 20);
  pen.fillStyle = "#555"; pen.fillText("level, % of full scale; pixels per bin", left + 4, canvas.height - 1);
}

function showSettings(s) {
  settings = s;
  document.getElementById("identity").textContent = s.model + ", serial " + s.serial + " (" + s.camera + "), trigger " + s.trigger +
    ": " + (s.exposure_us === null ? "-" : s.exposure_us + " us") + ", " + (s.gain_db === null ? "-" : s.gain_db + " dB") + ", " +
    s.pixel_format + ", region " + s.region_px.join(", ");
  if (!s.adjustable) return;
  document.getElementById("controls").hidden = false;
  document.getElementById("exposure_us").value = s.exposure_us;
  document.getElementById("gain_db").value = s.gain_db;
  document.getElementById("exposure_bounds").textContent = s.exposure_bounds_us ? s.exposure_bounds_us.join(" to ") : "none";
  document.getElementById("gain_bounds").textContent = s.gain_bounds_db ? s.gain_bounds_db.join(" to ") : "none";
  const select = document.getElementById("pixel_format");
  select.innerHTML = "";
  s.pixel_formats.forEach(f => { const o = document.createElement("option"); o.value = o.textContent = f; o.selected = f === s.pixel_format; select.appendChild(o); });
  ["x", "y", "w", "h"].forEach((k, i) => document.getElementById("region_" + k).value = s.region_px[i]);
  document.getElementById("region_bounds").textContent = "width " + s.width_bounds_px.join(" to ") + ", height " + s.height_bounds_px.join(" to ");
}

async function apply() {
  const number = id => Number(document.getElementById(id).value);
  const change = {
    exposure_us: number("exposure_us"), gain_db: number("gain_db"), pixel_format: document.getElementById("pixel_format").value,
    region_px: ["x", "y", "w", "h"].map(k => number("region_" + k)),
  };
  const message = document.getElementById("message");
  const reply = await fetch("settings", {method: "POST", headers: {"Content-Type": "application/json", "X-Rig-Token": token}, body: JSON.stringify(change)});
  const answer = await reply.json();
  if (reply.ok) {
    showSettings(answer); message.className = ""; message.textContent = "applied";
    body.dataset.settingsApplied = String(Number(body.dataset.settingsApplied) + 1);
  } else {
    message.className = "refused"; message.textContent = "refused: " + answer.error;
  }
}
document.getElementById("apply").addEventListener("click", apply);

async function refresh() {
  try {
    const picture = await fetch("frame.png?t=" + Date.now());
    document.getElementById("frame").src = URL.createObjectURL(await picture.blob());
    const stats = await (await fetch("stats.json")).json();
    document.getElementById("sharpness").textContent = stats.sharpness.toFixed(2);
    document.getElementById("peak").textContent = "peak " + stats.peak_sharpness.toFixed(2);
    document.getElementById("mean").textContent = stats.mean_percent.toFixed(1);
    document.getElementById("saturated").textContent = stats.saturated_percent.toFixed(2);
    document.getElementById("fps").textContent = stats.frames_per_s.toFixed(1);
    drawHistory(stats.sharpness_history);
    drawHistogram(stats.histogram, stats.saturated_percent);
    document.getElementById("status").textContent = stats.size[0] + " x " + stats.size[1] + " px, live";
    body.dataset.updates = String(Number(body.dataset.updates) + 1);
  } catch (error) {
    document.getElementById("status").textContent = "no frame: " + error;
  }
  setTimeout(refresh, REFRESH_MS);
}
fetch("settings.json").then(r => r.json()).then(showSettings);
refresh();
</script></body></html>
"""


def page(token: str) -> str:
    """The page, carrying the run's token (only a page from this server can read it)."""
    return _PAGE.replace("REFRESH_MS", str(REFRESH_MS)).replace("TOKEN", html.escape(token))
