// khc trace viewer: draws the scene embedded in the page (<script id="scene">) as SVG and
// steps through the run. No libraries and nothing fetched, so the file works offline and
// from file://. The scene's format is documented in khc/show/html.py.
(function () {
  "use strict";
  var started = performance.now();   // the opening's cost, on the page (bench/bench_viewer.py)
  var scene = JSON.parse(document.getElementById("scene").textContent);
  var SVGNS = "http://www.w3.org/2000/svg";
  var C = 40;                      // pixels per cell unit in the SVG's own coordinates
  var PAD = 6;
  var LABEL_LIMIT = 400;           // more cells than this: names in tooltips only
  var OUTLINE = [                  // hierarchy outlines, top level first
    {colour: "#6a3d9a", width: 6}, {colour: "#1f78b4", width: 4},
    {colour: "#33a02c", width: 2.5}, {colour: "#999999", width: 1.5}];
  // the graph form's groups (the top level's nodes) as disc edges: Tableau 10
  var GROUPS = ["#4e79a7", "#f28e2b", "#59a14f", "#e15759", "#76b7b2", "#edc948", "#b07aa1",
                "#ff9da7", "#9c755f", "#bab0ac"];
  // YlOrRd: a belief's share of the step's largest belief, white where it is zero
  var RAMP = [[255, 255, 204], [254, 217, 118], [253, 141, 60], [227, 26, 28], [128, 0, 38]];

  var svg = document.getElementById("map");
  var slider = document.getElementById("step");
  var playButton = document.getElementById("play");
  var speed = document.getElementById("speed");
  var episodeSelect = document.getElementById("episode");

  function el(name, attrs, parent) {
    var node = document.createElementNS(SVGNS, name);
    for (var k in attrs) { node.setAttribute(k, attrs[k]); }
    if (parent) { parent.appendChild(node); }
    return node;
  }
  function text(id, value) { document.getElementById(id).textContent = value; }
  function centre(i) {
    var c = scene.cells[i];
    return [(c.x + 0.5) * C, (c.y + 0.5) * C];
  }
  function colour(t) {
    var x = Math.max(0, Math.min(1, t)) * (RAMP.length - 1);
    var j = Math.min(RAMP.length - 2, Math.floor(x));
    var f = x - j, a = RAMP[j], b = RAMP[j + 1];
    return "rgb(" + [0, 1, 2].map(function (k) {
      return Math.round(a[k] + (b[k] - a[k]) * f);
    }).join(",") + ")";
  }

  // --- the map, drawn once -------------------------------------------------------------
  svg.setAttribute("viewBox", [-PAD, -PAD, scene.width * C + 2 * PAD,
                               scene.height * C + 2 * PAD].join(" "));
  var defs = el("defs", {}, svg);
  var hatch = el("pattern", {id: "cut-hatch", width: 8, height: 8, patternUnits: "userSpaceOnUse",
                             patternTransform: "rotate(45)"}, defs);
  el("line", {x1: 0, y1: 0, x2: 0, y2: 8, stroke: "#b3261e", "stroke-width": 2.5,
              "stroke-opacity": 0.7}, hatch);
  var gEdges = el("g", {id: "edges"}, svg);
  var gCells = el("g", {id: "cells"}, svg);
  var gCut = el("g", {id: "cut"}, svg);
  var gOutlines = el("g", {id: "outlines"}, svg);
  var gWalls = el("g", {id: "walls"}, svg);
  var gLabels = el("g", {id: "labels"}, svg);
  var grid = scene.form === "grid";

  (scene.edges || []).forEach(function (e) {
    var a = centre(e[0]), b = centre(e[1]);
    el("line", {"class": "edge", x1: a[0], y1: a[1], x2: b[0], y2: b[1]}, gEdges);
  });
  var cells = scene.cells.map(function (c, i) {
    var attrs = {"class": c.cut ? "cell cut" : "cell", id: "cell-" + i, "data-name": c.name,
                 "data-belief": "0",
                 fill: "#ffffff"};
    var node;
    if (grid) {
      attrs.x = c.x * C; attrs.y = c.y * C; attrs.width = C; attrs.height = C;
      node = el("rect", attrs, gCells);
    } else {
      var p = centre(i);
      attrs.cx = p[0]; attrs.cy = p[1]; attrs.r = 0.35 * C;
      if (c.group !== undefined) {
        // a style, not attributes: the stylesheet's .cell stroke would win over those
        attrs.style = "stroke: " + GROUPS[c.group % GROUPS.length] + "; stroke-width: 3px";
        attrs["data-group"] = scene.groups[c.group];
      }
      node = el("circle", attrs, gCells);
    }
    if (c.cut) {       // hatched over its belief colour: cut off from the rest of the world
      var mark = grid ? {x: c.x * C, y: c.y * C, width: C, height: C}
                      : {cx: (c.x + 0.5) * C, cy: (c.y + 0.5) * C, r: 0.35 * C};
      mark["class"] = "cut-mark"; mark["data-name"] = c.name; mark.fill = "url(#cut-hatch)";
      el(grid ? "rect" : "circle", mark, gCut);
    }
    var tip = el("title", {}, node);
    var where = (c.path || []).join(" \u203a ");
    tip.textContent = c.name + (where ? " \u2014 " + where : "") +
      (c.cut ? "\n(cut off from the rest of the world)" : "");
    node.khcTip = tip.textContent;
    return node;
  });
  (scene.outlines || []).forEach(function (o) {
    var style = OUTLINE[Math.min(o.level - 1, OUTLINE.length - 1)];
    var d = o.segments.map(function (s) {
      return "M" + s[0] * C + " " + s[1] * C + "L" + s[2] * C + " " + s[3] * C;
    }).join("");
    var path = el("path", {"class": "outline", d: d, stroke: style.colour,
                           "stroke-width": style.width, "data-level": o.level}, gOutlines);
    if (o.name) { el("title", {}, path).textContent = o.name; }
  });
  (scene.walls || []).forEach(function (s) {
    el("line", {"class": "wall", x1: s[0] * C, y1: s[1] * C, x2: s[2] * C, y2: s[3] * C}, gWalls);
  });
  var labels = [];
  if (scene.cells.length <= LABEL_LIMIT) {
    labels = scene.cells.map(function (c, i) {
      // a grid cell's name in its top left corner, a disc's below it: clear of the markers
      var p = centre(i);
      var node = el("text", grid ? {"class": "label corner", x: c.x * C + 0.1 * C,
                                    y: c.y * C + 0.18 * C}
                                 : {"class": "label", x: p[0], y: p[1] + 0.55 * C}, gLabels);
      node.textContent = c.name;
      return node;
    });
  }
  var legend = document.getElementById("outline-legend");
  (scene.outlines || []).forEach(function (o) {
    var style = OUTLINE[Math.min(o.level - 1, OUTLINE.length - 1)];
    var key = document.createElement("span");
    key.style.cssText = "display:inline-block;width:18px;height:0;border-top:" +
      Math.max(2, style.width / 2) + "px solid " + style.colour;
    var words = document.createElement("span");
    words.textContent = o.name || "level " + o.level;
    var line = document.createElement("div");
    line.appendChild(key); line.appendChild(words);
    legend.appendChild(line);
  });
  (scene.groups || []).forEach(function (name, g) {
    var key = document.createElement("span");
    key.style.cssText = "display:inline-block;width:12px;height:12px;border-radius:50%;" +
      "border:3px solid " + GROUPS[g % GROUPS.length];
    var words = document.createElement("span");
    words.textContent = name;
    var line = document.createElement("div");
    line.appendChild(key); line.appendChild(words);
    legend.appendChild(line);
  });
  legend.hidden = !(scene.outlines || []).length && !(scene.groups || []).length;
  document.getElementById("cut-legend").hidden = !scene.cells.some(function (c) {
    return c.cut;
  });
  var trail = el("polyline", {id: "trail", points: ""}, svg);
  var likely = el("circle", {id: "likely", r: 0.42 * C, visibility: "hidden"}, svg);
  var truth = el("circle", {id: "truth", r: 0.26 * C, visibility: "hidden"}, svg);

  // --- stepping ------------------------------------------------------------------------
  var episode = scene.episodes[0];
  var current = 0;
  var lit = [];                    // cells coloured by the step shown, to reset cheaply
  var timer = null;

  function place(marker, i) {
    if (i === null || i === undefined) { marker.setAttribute("visibility", "hidden"); return; }
    var p = centre(i);
    marker.setAttribute("cx", p[0]); marker.setAttribute("cy", p[1]);
    marker.setAttribute("visibility", "visible");
  }
  function paintBelief(b) {
    lit.forEach(function (i) {
      var n = cells[i];
      n.setAttribute("fill", "#ffffff"); n.setAttribute("data-belief", "0");
      n.firstChild.textContent = n.khcTip;
      if (labels.length) { labels[i].classList.remove("on-dark"); }
    });
    lit = b.i.slice();
    var top = 0;
    b.p.forEach(function (p) { if (p > top) { top = p; } });
    b.i.forEach(function (i, k) {
      var n = cells[i], p = b.p[k];
      n.setAttribute("fill", colour(top > 0 ? p / top : 0));
      if (labels.length && p / top > 0.6) { labels[i].classList.add("on-dark"); }
      n.setAttribute("data-belief", String(p));
      n.firstChild.textContent = n.khcTip + "\nbelief " + p.toPrecision(3);
    });
    var order = b.i.map(function (i, k) { return k; })
      .sort(function (a, z) { return b.p[z] - b.p[a]; }).slice(0, 5);
    var list = document.getElementById("belief-top");
    list.textContent = "";
    order.forEach(function (k) {
      var li = document.createElement("li");
      var name = document.createElement("span");
      name.textContent = scene.cells[b.i[k]].name;
      var value = document.createElement("span");
      value.textContent = b.p[k].toFixed(3);
      li.appendChild(name); li.appendChild(value);
      list.appendChild(li);
    });
  }
  function show(k) {
    var steps = episode.steps;
    k = Math.max(0, Math.min(steps.length - 1, k));
    current = k;
    var s = steps[k];
    slider.value = String(k);
    document.body.setAttribute("data-step", String(k));
    text("step-label", "step " + s.step + " of " + steps[steps.length - 1].step);
    text("action", s.action === null ? "\u2014 (start)" : s.action);
    text("observation", s.observation === null ? "\u2014" : s.observation);
    text("state", s.state === null ? "not known" : scene.cells[s.state].name);
    var levels = Object.keys(s.most_likely || {}).sort(function (a, z) { return a - z; });
    text("most-likely", levels.map(function (l) { return s.most_likely[l]; })
      .join(" \u203a ") || "\u2014");
    var control = document.getElementById("control");
    control.textContent = "";
    (s.control || []).forEach(function (name, depth) {
      var li = document.createElement("li");
      li.style.setProperty("--depth", depth);
      li.textContent = name;
      control.appendChild(li);
    });
    if (!s.control || s.control.length === 0) {
      var none = document.createElement("li");
      none.textContent = "\u2014";
      control.appendChild(none);
    }
    var was = svg.querySelector(".cell.true");
    if (was) { was.classList.remove("true"); }
    if (s.state !== null) { cells[s.state].classList.add("true"); }
    place(truth, s.state);
    place(likely, s.likely);
    trail.setAttribute("points", steps.slice(0, k + 1)
      .filter(function (t) { return t.state !== null; })
      .map(function (t) { return centre(t.state).join(","); }).join(" "));
    paintBelief(s.belief);
  }
  function pause() {
    if (timer !== null) { clearInterval(timer); timer = null; }
    playButton.textContent = "\u25b6 play";
    playButton.setAttribute("aria-pressed", "false");
  }
  function play() {
    if (current >= episode.steps.length - 1) { show(0); }
    pause();
    timer = setInterval(function () {
      if (current >= episode.steps.length - 1) { pause(); return; }
      show(current + 1);
    }, 1000 / Number(speed.value));
    playButton.textContent = "\u23f8 pause";
    playButton.setAttribute("aria-pressed", "true");
  }
  function chooseEpisode(e) {
    pause();
    episode = scene.episodes[e];
    slider.max = String(episode.steps.length - 1);
    var o = document.getElementById("outcome");
    o.textContent = episode.outcome + (episode.failure ? " (" + episode.failure + ")" : "");
    o.className = "outcome-" + episode.outcome;
    text("route", (episode.start || "?") + " \u2192 " + (episode.goal || "?"));
    show(0);
  }

  slider.addEventListener("input", function () { pause(); show(Number(slider.value)); });
  playButton.addEventListener("click", function () {
    if (timer === null) { play(); } else { pause(); }
  });
  speed.addEventListener("change", function () { if (timer !== null) { play(); } });
  document.getElementById("first").addEventListener("click", function () { pause(); show(0); });
  document.getElementById("prev").addEventListener("click", function () {
    pause(); show(current - 1);
  });
  document.getElementById("next").addEventListener("click", function () {
    pause(); show(current + 1);
  });
  document.getElementById("last").addEventListener("click", function () {
    pause(); show(episode.steps.length - 1);
  });
  document.addEventListener("keydown", function (ev) {
    // the slider moves itself on arrow keys (and says so with an input event)
    if (ev.target === slider || ev.target === speed || ev.target === episodeSelect) { return; }
    if (ev.ctrlKey || ev.metaKey || ev.altKey) { return; }      // the browser's own shortcuts
    if (ev.key === "ArrowRight") { pause(); show(current + 1); }
    else if (ev.key === "ArrowLeft") { pause(); show(current - 1); }
    else if (ev.key === "Home") { pause(); show(0); }
    else if (ev.key === "End") { pause(); show(episode.steps.length - 1); }
    else if (ev.key === " ") { if (timer === null) { play(); } else { pause(); } }
    else { return; }
    ev.preventDefault();
  });
  scene.episodes.forEach(function (e, i) {
    var option = document.createElement("option");
    option.value = String(i);
    option.textContent = "episode " + e.episode + " (" + e.outcome + ")";
    episodeSelect.appendChild(option);
  });
  episodeSelect.hidden = scene.episodes.length < 2;
  episodeSelect.addEventListener("change", function () {
    chooseEpisode(Number(episodeSelect.value));
  });
  document.getElementById("ramp").style.background = "linear-gradient(to right, " +
    RAMP.map(function (c) { return "rgb(" + c.join(",") + ")"; }).join(",") + ")";
  var opening = scene.open || 0;
  episodeSelect.value = String(opening);
  chooseEpisode(opening);
  document.body.setAttribute("data-draw-ms", String(performance.now() - started));
  document.body.setAttribute("data-ready", "true");
})();
