"""The explorer's widgets and figures (Panel and Bokeh, the ``explore`` extra).

:func:`build_app` draws what :class:`reliefvalve_lti.explorer.Explorer` computes: it receives
the explorer object (its sliders, its callbacks ``linear(values)`` and ``step(values)``) and a
runner class (:class:`reliefvalve_lti.explorer.LatestOnly`), and imports no analysis module.
:func:`serve_app` serves it on the loopback address.

The Bokeh models the views write to carry names, so that a browser test can read what is
plotted (``Bokeh.documents[0].get_model_by_name(name)``):

============  ==============================================================================
name          holds
============  ==============================================================================
``verdict``   ``Div``: the one-line verdict
``poles``     ``ColumnDataSource``: ``re``, ``im`` [rad/s], ``mode``, ``zeta`` of every pole
``modes``     ``Div``: the table of modes
``bode``      ``ColumnDataSource``: ``omega`` [rad/s], ``mag_<key>`` [dB], ``phase_<key>`` [deg]
              for ``main``, ``pilot``, ``coupled``
``step``      ``ColumnDataSource``: ``t`` [s], ``p_s`` [MPa]
``step_text`` ``Div``: the step metrics
============  ==============================================================================
"""
from __future__ import annotations

import asyncio
import html
import socket

from ..units import to_mpa

__all__ = ["build_app", "serve_app", "BODE_KEYS", "free_port", "make_models", "draw_linear", "draw_step",
           "plot_step_view"]

BODE_KEYS = {"main": "main loop", "pilot": "pilot loop", "coupled": "p_s/Q (re DC)"}
"""Column key of the ``bode`` source -> label of the :class:`~reliefvalve_lti.loops.BodeData`."""

_COLORS = {"main": "#1f77b4", "pilot": "#ff7f0e", "coupled": "#2ca02c"}
_WIDTH, _HEIGHT = 470, 300
_FAR = 1.0e5   # poles beyond this |p| [rad/s] are listed, not framed, in the pole map
_TABLE_ROWS = 10   # modes listed by frequency in the table; with a line the rest are summarised


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def make_models():
    """The figures and texts of the explorer, as ``{name: Bokeh model}`` (see the module docstring)."""
    from bokeh.models import ColumnDataSource, Div, HoverTool, Range1d
    from bokeh.plotting import figure

    poles = ColumnDataSource(dict(re=[], im=[], mode=[], zeta=[]), name="poles")
    fp = figure(width=_WIDTH, height=_HEIGHT - 40, title="poles of the coupled model (p_s/Q)",
                x_axis_label="Re p [rad/s]", y_axis_label="Im p [rad/s]", name="pole_map",
                x_range=Range1d(-1, 1), y_range=Range1d(-1, 1), tools="pan,wheel_zoom,box_zoom,reset,save")
    r = fp.scatter("re", "im", source=poles, size=11, marker="x", line_width=2.5, color="#d62728")
    fp.add_tools(HoverTool(renderers=[r], tooltips=[("mode", "@mode"), ("zeta", "@zeta{0.0000}"),
                                                    ("p", "@re{0.000a} + @im{0.000a} j")]))
    fp.line([0, 0], [-1e9, 1e9], color="gray", line_dash="dashed")

    cols = {"omega": []}
    for k in BODE_KEYS:
        cols[f"mag_{k}"] = []
        cols[f"phase_{k}"] = []
    bode = ColumnDataSource(cols, name="bode")
    fm = figure(width=_WIDTH, height=_HEIGHT - 40, x_axis_type="log", title="Bode: loop gains and p_s/Q",
                y_axis_label="magnitude [dB]", name="bode_mag", tools="pan,wheel_zoom,box_zoom,reset,save")
    fph = figure(width=_WIDTH, height=_HEIGHT - 60, x_axis_type="log", x_range=fm.x_range,
                 x_axis_label="omega [rad/s]", y_axis_label="phase [deg]", name="bode_phase",
                 tools="pan,wheel_zoom,box_zoom,reset,save")
    for k, label in BODE_KEYS.items():
        fm.line("omega", f"mag_{k}", source=bode, color=_COLORS[k], line_width=2, legend_label=label)
        fph.line("omega", f"phase_{k}", source=bode, color=_COLORS[k], line_width=2)
    fm.line([1, 1e6], [0, 0], color="gray", line_dash="dotted")
    fm.legend.location = "bottom_left"
    fm.legend.label_text_font_size = "9pt"

    step = ColumnDataSource(dict(t=[], p_s=[]), name="step")
    fs = figure(width=2 * _WIDTH, height=_HEIGHT - 40, title="nonlinear step response of p_s",
                x_axis_label="t [s]", y_axis_label="p_s [MPa]", name="step_plot",
                tools="pan,wheel_zoom,box_zoom,reset,save")
    fs.line("t", "p_s", source=step, color="#1f77b4", line_width=2)

    verdict = Div(text="", name="verdict", styles={"font-size": "15px", "font-weight": "bold"}, width=1300)
    modes = Div(text="", name="modes", width=_WIDTH + 20)
    step_text = Div(text="", name="step_text", width=_WIDTH)
    return dict(poles=poles, pole_map=fp, bode=bode, bode_mag=fm, bode_phase=fph, step=step, step_plot=fs,
                verdict=verdict, modes=modes, step_text=step_text)


def draw_linear(views, m):
    """Write :class:`~reliefvalve_lti.explorer.LinearViews` (or an error text) into the figures."""
    if isinstance(views, str):
        m["verdict"].text = html.escape(views, quote=False)
        m["verdict"].styles = {"font-size": "15px", "font-weight": "bold", "color": "#7f7f7f"}
        return
    tab = views.pole_table()
    m["poles"].data = tab
    near = [(r, i) for r, i in zip(tab["re"], tab["im"]) if abs(complex(r, i)) < _FAR] or list(zip(tab["re"], tab["im"]))
    re_min = min(r for r, _ in near)
    im_max = max(abs(i) for _, i in near) or 1.0
    m["pole_map"].x_range.update(start=1.15 * re_min, end=-0.1 * re_min)
    m["pole_map"].y_range.update(start=-1.15 * im_max, end=1.15 * im_max)
    far = sum(1 for r, i in zip(tab["re"], tab["im"]) if abs(complex(r, i)) >= _FAR)
    m["pole_map"].title.text = ("poles of the coupled model" +
                                (f" ({far} off the frame, see the table)" if far else ""))
    b = views.bode
    mag, ph = b.magnitude_db, b.phase_deg
    data = {"omega": b.omega}
    for k, label in BODE_KEYS.items():
        data[f"mag_{k}"] = mag[label]
        data[f"phase_{k}"] = ph[label]
    m["bode"].data = data
    m["bode_mag"].title.text = f"Bode: {b.title}"
    v = views.verdict
    m["verdict"].text = html.escape(v.text, quote=False)
    m["verdict"].styles = {"font-size": "15px", "font-weight": "bold", "color": "#2ca02c" if v.stable else "#d62728"}
    shown = list(views.modes)
    more = ""
    if len(shown) > _TABLE_ROWS + 2:      # a line adds a mode per line harmonic: list the first ones
        rest = shown[_TABLE_ROWS:]
        shown = shown[:_TABLE_ROWS] + ([v.mode] if v.mode in rest else [])
        n_more = len(views.modes) - len(shown)
        top = max(md.omega_n for md in views.modes)
        more = (f"<tr><td colspan='2'><i>{n_more} more modes up to {top:.4g} rad/s "
                f"(every pole is in the pole map's data)</i></td></tr>")
    rows = "".join(f"<tr><td>{html.escape(md.name, quote=False)}</td><td>{md.zeta:.4f}</td></tr>" for md in shown)
    m["modes"].text = ("<table style='font-size:12px'><tr><th align='left'>mode</th>"
                       "<th style='white-space:nowrap'>damping ratio</th></tr>"
                       f"{rows}{more}</table>")


def draw_step(view, m):
    """Write :class:`~reliefvalve_lti.explorer.StepView` (or an error text) into the figures."""
    if isinstance(view, str):
        m["step_text"].text = html.escape(view, quote=False)
        m["step"].data = dict(t=[], p_s=[])
        return
    t, p = view.trace()
    m["step"].data = dict(t=t, p_s=to_mpa(p))
    alone = ", behind the inlet line" if getattr(view, "note", "") else ""
    m["step_plot"].title.text = (f"nonlinear step response of p_s (flow step from rest at t = {view.t_step:g} s"
                                 f"{alone})")
    m["step_text"].text = html.escape(view.text, quote=False)


def plot_step_view(view, ax=None, **kwargs):
    """Matplotlib plot of a :class:`~reliefvalve_lti.explorer.StepView`: ``p_s`` [MPa] against
    ``t`` [s]; returns the line."""
    import matplotlib.pyplot as plt
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.4), layout="constrained")
    (line,) = ax.plot(view.t, to_mpa(view.p_s), **kwargs)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("p_s [MPa]")
    ax.set_title(view.text, fontsize=8)
    ax.grid(True, alpha=0.3)
    return line


def _scheduler(doc, push=None):
    """Where a finished computation may change the figures: the Bokeh session's next tick (server),
    the kernel's event loop followed by ``push()`` (a notebook, where Bokeh models changed in place
    must be pushed to the page), or at once (no event loop)."""
    try:
        loop = asyncio.get_running_loop()
    except RuntimeError:
        loop = None

    def in_notebook(fn):
        fn()
        if push is not None:
            push()

    def schedule(fn):
        if doc is not None and getattr(doc, "session_context", None) is not None:
            doc.add_next_tick_callback(fn)
        elif loop is not None and loop.is_running():
            loop.call_soon_threadsafe(in_notebook, fn)
        else:
            fn()
    return schedule


def build_app(explorer, runner):
    """The explorer's Panel layout.

    Parameters
    ----------
    explorer : reliefvalve_lti.explorer.Explorer
        Sliders, values and callbacks.
    runner : type
        :class:`reliefvalve_lti.explorer.LatestOnly` (one per view).

    Returns
    -------
    panel.Column
        The layout; ``layout.explorer_models`` holds the named Bokeh models and
        ``layout.explorer_runners`` the two runners (``linear``, ``step``).
    """
    import panel as pn

    m = make_models()
    # Panel >= 1.9 calls a widget's caption `label` (`name` is deprecated there)
    caption = "label" if "label" in pn.widgets.FloatSlider.param else "name"
    sliders = {}
    for s in explorer.sliders:
        v = explorer.values[s.name]     # a valve outside the default range widens it
        sliders[s.name] = pn.widgets.FloatSlider(**{caption: s.label}, start=min(s.start, v), end=max(s.end, v),
                                                 step=s.step, value=v, width=280,
                                                 css_classes=[f"slider-{s.name}"])
    model = pn.widgets.RadioButtonGroup(**{caption: "valve"}, options=list(explorer.models),
                                        value=explorer.values["model"], width=280)
    shown = []       # the layout, once built (pushed to a notebook page after each update)
    schedule = _scheduler(pn.state.curdoc, push=lambda: pn.io.push_notebook(*shown))
    lin = runner(explorer.linear, lambda r: draw_linear(r, m), schedule)
    stp = runner(explorer.step, lambda r: draw_step(r, m), schedule)

    def values():
        v = {k: w.value for k, w in sliders.items()}
        v["model"] = model.value
        return v

    def changed(*_events):
        v = values()
        lin.submit(v)
        stp.submit(v)

    for w in list(sliders.values()) + [model]:
        w.param.watch(changed, "value")

    upload = pn.widgets.FileInput(accept=".toml", width=280)

    def uploaded(event):
        if not event.new:
            return
        try:
            new = explorer.load_file(event.new, upload.filename or "parameters.toml")
        except ValueError as exc:        # the package's errors (ParameterFileError, ParameterError)
            m["verdict"].text = html.escape(f"cannot use {upload.filename}: {exc}", quote=False)
            return
        for k, w in sliders.items():
            w.start, w.end = min(w.start, new[k]), max(w.end, new[k])
        with pn.io.hold():
            for k, w in sliders.items():
                w.value = new[k]
        changed()

    upload.param.watch(uploaded, "value")

    v0 = values()
    draw_linear(explorer.linear(v0), m)
    draw_step(explorer.step(v0), m)

    side = pn.Column(pn.pane.Markdown("### Valve", margin=(0, 10)), model, *sliders.values(),
                     pn.pane.Markdown("parameter file (TOML):", margin=(0, 10)), upload,
                     pn.pane.Bokeh(m["step_text"]), width=310)
    grid = pn.Column(pn.Row(pn.Column(pn.pane.Bokeh(m["pole_map"]), pn.pane.Bokeh(m["modes"])),
                            pn.Column(pn.pane.Bokeh(m["bode_mag"]), pn.pane.Bokeh(m["bode_phase"]))),
                     pn.pane.Bokeh(m["step_plot"]))
    layout = pn.Column(pn.pane.Markdown("## reliefvalve explorer", margin=(0, 10)), pn.pane.Bokeh(m["verdict"]),
                       pn.Row(side, grid))
    shown.append(layout)
    layout.explorer_models = m
    layout.explorer_runners = {"linear": lin, "step": stp}
    layout.explorer_widgets = dict(sliders, model=model, upload=upload)
    return layout


def serve_app(factory, *, port=None, show=False, on_ready=None):
    """Serve ``factory()`` (one layout per browser session) at ``http://127.0.0.1:PORT/``.

    Binds the loopback address only; ``port`` None picks a free one.  Runs until interrupted:
    on ``KeyboardInterrupt`` (Ctrl-C, or SIGTERM through the CLI) the server is stopped and the
    interrupt re-raised.
    """
    import panel as pn

    port = free_port() if port is None else int(port)
    server = pn.serve({"/": factory}, port=port, address="127.0.0.1", show=show, start=False, verbose=False,
                      title="reliefvalve explorer",
                      websocket_origin=[f"127.0.0.1:{port}", f"localhost:{port}"])
    url = f"http://127.0.0.1:{port}/"
    if on_ready is not None:
        server.io_loop.add_callback(on_ready, url)
    try:
        server.start()
        server.io_loop.start()
    finally:
        server.stop()
