"""Keyboard shortcuts in every console page: Esc is the emergency stop, from anywhere on the page.

viser has no key events, so a small script is sent to each verified browser (viser's own
``RunJavascriptMessage``, the way it sends plotly): it listens on the window in the capture
phase and presses the page's own buttons, so a shortcut does exactly what the button does
(and is refused the same way when the button is disabled or absent):

- ``Esc``: EMERGENCY STOP, always, also while typing in a field or with a dialog open;
- ``S`` start phase, ``P`` pause / resume, ``X`` stop phase early (opens its confirmation),
  ``N`` puts the cursor in the note field: only while no field has the cursor and no
  confirmation is open; in the note field, ``Enter`` keeps the note.
"""

from __future__ import annotations

import viser
from viser import _messages

ESTOP_LABEL = "EMERGENCY STOP (Esc)"
START_LABEL = "Start phase (S)"
PAUSE_LABEL = "Pause (P)"
RESUME_LABEL = "Resume (P)"
STOP_LABEL = "Stop phase early… (X)"
NOTE_FIELD = "Note"
NOTE_BUTTON = "Add note (N, Enter)"

SCRIPT = """
if (!window.__shadowpsrKeys) {
  window.__shadowpsrKeys = true;
  const visible = (b) => b.offsetParent !== null || b.getClientRects().length > 0;
  const button = (label) => Array.from(document.querySelectorAll('button'))
      .find((b) => b.textContent.trim() === label && visible(b));
  const press = (label) => {
    const b = button(label);
    if (b && !b.disabled && b.getAttribute('data-disabled') === null) { b.click(); return true; }
    return false;
  };
  const fieldLabel = (element) => {
    const row = element.closest('.mantine-Flex-root');
    const label = row ? row.querySelector('label') : null;
    return label ? label.textContent.trim() : '';
  };
  window.addEventListener('keydown', (event) => {
    if (event.key === 'Escape') {
      press(%(estop)s);
      event.preventDefault();
      return;
    }
    const target = event.target;
    const typing = target && (target.tagName === 'INPUT' || target.tagName === 'TEXTAREA' || target.isContentEditable);
    if (typing) {
      if (event.key === 'Enter' && !event.shiftKey && fieldLabel(target) === %(note_field)s) {
        event.preventDefault();
        target.blur();  // the field sends its value first
        setTimeout(() => press(%(note_button)s), 250);
      }
      return;
    }
    if (event.ctrlKey || event.metaKey || event.altKey || document.querySelector('[role=dialog]')) return;
    const key = event.key.toLowerCase();
    if (key === 's') press(%(start)s);
    else if (key === 'p') { if (!press(%(pause)s)) press(%(resume)s); }
    else if (key === 'x') press(%(stop)s);
    else if (key === 'n') {
      const field = Array.from(document.querySelectorAll('input, textarea')).find((f) => fieldLabel(f) === %(note_field)s);
      if (field) { field.focus(); event.preventDefault(); }
    }
  }, true);
}
"""


def shortcut_script() -> str:
    """The page script with the console's button labels filled in."""
    import json

    labels = {"estop": ESTOP_LABEL, "start": START_LABEL, "pause": PAUSE_LABEL, "resume": RESUME_LABEL,
              "stop": STOP_LABEL, "note_field": NOTE_FIELD, "note_button": NOTE_BUTTON}
    return SCRIPT % {name: json.dumps(label) for name, label in labels.items()}


def install_shortcuts(client: viser.ClientHandle) -> None:
    """Send the shortcut script to one browser (it installs itself once per page)."""
    client._websock_connection.queue_message(_messages.RunJavascriptMessage(source=shortcut_script()))
