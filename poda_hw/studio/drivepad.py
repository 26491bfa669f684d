"""Driving by hand in the page: the pad (speed up the pad, turn sideways: left turns left) and the keys.

viser has no pointer-pad widget and reports no key events of its own, so: the pad is a small HTML
element (`gui.add_html`; its inline handlers run in the page) that writes "SPEED TURN" into the
`Pad` text field through the field's own input event, which viser sends like any typed value — no
other channel, no other listener; the keys are viser's command-palette hotkeys (`gui.add_command`,
Mantine's useHotkeys: they act while no text field has the focus). The pad stays where it was
released (a set point, not a spring: letting go does not stop the walk).

    pad_html(top_mps, max_turn_dps, speed_mps, turn_dps)   # the pad's HTML, its puck at the values
    pad_value(speed_mps, turn_dps)                          # "0.040 +20": the Pad field's text
    parse_pad("0.040 +20", top_mps, max_turn_dps)          # (0.04, 20.0), or PodaError (one line)
"""

from __future__ import annotations

import math

from ..errors import PodaError

#: (label in the command palette, hotkey, action) — Panels.key does the action
KEYS = [("Faster (arrow up)", "arrowup", "faster"), ("Faster (W)", "W", "faster"),
        ("Slower (arrow down)", "arrowdown", "slower"), ("Slower (S)", "S", "slower"),
        ("Turn left (arrow left)", "arrowleft", "left"), ("Turn left (A)", "A", "left"),
        ("Turn right (arrow right)", "arrowright", "right"), ("Turn right (D)", "D", "right"),
        ("Stop (space)", "space", "stop"), ("E-STOP (Escape)", "escape", "estop")]
#: a speed key steps the top speed over this many steps; a turn key this much (deg/s)
SPEED_KEY_STEPS = 10
TURN_KEY_STEP_DPS = 10.0
#: the pad's height (px) and how often it writes while dragged (ms)
PAD_HEIGHT_PX = 130
PAD_EVERY_MS = 100

# The page side, run by the pad's handlers: the pointer's place → the puck and (at most every
# PAD_EVERY_MS, and at release) "SPEED TURN" written into the Pad field (React's value setter, then
# an input event: what typing does). No double quotes: it sits in an HTML attribute.
_JS = ("window.podaPad=window.podaPad||function(el,ev,fin){"
       "var r=el.getBoundingClientRect();"
       "var x=Math.min(1,Math.max(-1,(ev.clientX-r.left)/r.width*2-1));"
       "var y=Math.min(1,Math.max(0,1-(ev.clientY-r.top)/r.height));"
       "var p=el.querySelector('[data-puck]');"
       "p.style.left=((x+1)*50)+'%';p.style.top=((1-y)*100)+'%';"
       "var now=Date.now();if(!fin&&now-(el._t||0)<EVERY)return;el._t=now;"
       "var v=(y*el.dataset.top).toFixed(3)+' '+(-x*el.dataset.turn).toFixed(0);"
       "var l=Array.from(document.querySelectorAll('label')).find(function(e){return e.textContent==='Pad'});"
       "var n=l;while(n&&!n.querySelector('input'))n=n.parentElement;if(!n)return;"
       "var i=n.querySelector('input');"
       "Object.getOwnPropertyDescriptor(HTMLInputElement.prototype,'value').set.call(i,v);"
       "i.dispatchEvent(new Event('input',{bubbles:true}));};").replace("EVERY", str(PAD_EVERY_MS))


def pad_html(top_mps: float, max_turn_dps: float, speed_mps: float, turn_dps: float) -> str:
    """The pad, its puck at (turn, speed): up to `top_mps` at the top, ±`max_turn_dps` at the sides."""
    x = -turn_dps / max_turn_dps if max_turn_dps > 0 else 0.0
    y = speed_mps / top_mps if top_mps > 0 else 0.0
    left, top = (min(max(x, -1.0), 1.0) + 1) * 50, (1 - min(max(y, 0.0), 1.0)) * 100
    label = "position:absolute;font-size:10px;color:#888;pointer-events:none"
    return (f'<div data-poda-pad="1" data-top="{top_mps:g}" data-turn="{max_turn_dps:g}" title="drag: speed up, '
            f'turn sideways" style="position:relative;height:{PAD_HEIGHT_PX}px;margin:0 0.5em 0.5em;'
            'border:1px solid #999;border-radius:6px;background:#f4f6fa;touch-action:none;cursor:crosshair" '
            f'onpointerdown="this.setPointerCapture(event.pointerId);{_JS}podaPad(this,event,false)" '
            'onpointermove="if(this.hasPointerCapture(event.pointerId))podaPad(this,event,false)" '
            'onpointerup="podaPad(this,event,true)">'
            '<div style="position:absolute;left:50%;top:0;bottom:0;border-left:1px dashed #bbb"></div>'
            f'<span style="{label};left:4px;top:2px">{top_mps:g} m/s</span>'
            f'<span style="{label};left:4px;bottom:2px">0</span>'
            f'<span style="{label};left:4px;top:45%">left</span>'
            f'<span style="{label};right:4px;top:45%">right</span>'
            '<div data-puck="1" style="position:absolute;width:16px;height:16px;margin:-8px 0 0 -8px;'
            f'border-radius:8px;background:#228be6;pointer-events:none;left:{left:.2f}%;top:{top:.2f}%"></div>'
            '</div>')


def pad_value(speed_mps: float, turn_dps: float) -> str:
    """The Pad field's text for a speed and a turn."""
    return f"{speed_mps:.3f} {turn_dps:+.0f}"


def parse_pad(text: str, top_mps: float, max_turn_dps: float) -> tuple[float, float]:
    """(speed m/s, turn deg/s) of "SPEED TURN", each within the sliders' ranges (0..top_mps,
    ±max_turn_dps), rounded to their steps; PodaError (one line) otherwise."""
    parts = text.replace(",", " ").split()
    try:
        speed, turn = (float(p) for p in parts) if len(parts) == 2 else (math.nan, math.nan)
    except ValueError:
        speed = turn = math.nan
    if not (math.isfinite(speed) and math.isfinite(turn)):
        raise PodaError(f"Pad {text!r}: give a speed (m/s) and a turn (deg/s), e.g. '0.04 +20'")
    if not (0.0 <= speed <= top_mps and abs(turn) <= max_turn_dps):
        raise PodaError(f"Pad {text!r}: the speed goes 0..{top_mps:g} m/s and the turn ±{max_turn_dps:g} deg/s")
    return round(speed, 3), float(round(turn))
