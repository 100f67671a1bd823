// Tiny DOM helpers: build elements without innerHTML so data is never parsed as markup.

/**
 * Create an element. `attrs` keys: `class`, `text`, `on<Event>` (listener), `dataset`, `style`
 * (an object of CSSOM properties: the service's CSP forbids inline style attributes),
 * boolean attributes (true sets, false/null skips), anything else via setAttribute.
 */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === false || value === null || value === undefined) continue;
    if (key === 'class') el.className = value;
    else if (key === 'text') el.textContent = value;
    else if (key === 'dataset') Object.assign(el.dataset, value);
    else if (key === 'style') Object.assign(el.style, value); // CSSOM: allowed by the CSP
    else if (key.startsWith('on') && typeof value === 'function') {
      el.addEventListener(key.slice(2).toLowerCase(), value);
    } else if (key === 'value') el.value = value;
    else if (value === true) el.setAttribute(key, '');
    else el.setAttribute(key, String(value));
  }
  append(el, children);
  return el;
}

function append(el, children) {
  for (const child of children.flat(Infinity)) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
}

/** Replace all children of `el`. */
export function mount(el, ...children) {
  el.replaceChildren();
  append(el, children);
  return el;
}

/** Show a message in the page's status region (announced to screen readers). */
export function announce(message, kind = 'info') {
  const region = document.getElementById('status');
  if (!region) return;
  region.textContent = message;
  region.dataset.kind = kind;
}

/** Draw the page on screen again (the router's hashchange: the same route, its data read
 * anew). */
export function redrawPage() {
  window.dispatchEvent(new HashChangeEvent('hashchange'));
}

let pending = '';
/** Show `message` in the status region once the next page is drawn (the router clears it
 * when a page starts: an announcement made just before a redraw would be lost). */
export function announceNext(message) {
  pending = message;
}

/** The announcement waiting for the page being drawn ('' when none), taken once. */
export function takeAnnouncement() {
  const message = pending;
  pending = '';
  return message;
}

let idCounter = 0;
/** A unique id for label/for pairs. */
export function uid(prefix = 'id') {
  idCounter += 1;
  return `${prefix}-${idCounter}`;
}

/** A labelled form field. */
export function field(label, input, hint) {
  const id = input.id || uid('f');
  input.id = id;
  const hintEl = hint ? h('small', { class: 'hint', id: `${id}-hint` }, hint) : null;
  if (hintEl) input.setAttribute('aria-describedby', hintEl.id);
  return h('div', { class: 'field' }, h('label', { for: id }, label), input, hintEl);
}
