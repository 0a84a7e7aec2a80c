// The run history: GET /api/runs -> {"runs": [{"name", "summary", "final_state", "files":
// [url, ...], "plots": [url, ...]}]}, newest first (server.py lists the folders under --out).

const tbody = document.querySelector("#runs tbody");
const msg = document.getElementById("runsmsg");

async function load() {
  let data;
  try {
    const r = await fetch("/api/runs", { credentials: "same-origin" });
    if (!r.ok) throw new Error(`HTTP ${r.status}`);
    data = await r.json();
  } catch (e) {
    msg.textContent = `could not list the runs: ${e.message}`;
    return;
  }
  const runs = (data && data.runs) || [];
  msg.textContent = runs.length ? `${runs.length} run folder(s)` : "no runs yet";
  document.getElementById("runs").hidden = runs.length === 0;
  for (const run of runs) {
    const tr = document.createElement("tr");
    const name = document.createElement("td");
    name.textContent = run.name;
    const summary = document.createElement("td");
    summary.className = "summary";
    summary.textContent = run.summary || "(no summary: the run did not finish)";
    const plots = document.createElement("td");
    for (const url of run.files || []) {
      if (url.endsWith(".png")) continue;
      const a = document.createElement("a");
      a.href = url;
      a.textContent = url.split("/").pop();
      a.className = "file";
      plots.appendChild(a);
    }
    for (const url of run.plots || []) {
      const a = document.createElement("a");
      a.href = url;
      a.target = "_blank";
      a.rel = "noopener";
      const img = document.createElement("img");
      img.src = url;
      img.alt = url.split("/").pop();
      img.loading = "lazy";
      a.appendChild(img);
      plots.appendChild(a);
    }
    tr.append(name, summary, plots);
    tbody.appendChild(tr);
  }
}

load();
