// A sortable data table: header buttons toggle ascending/descending, aria-sort kept in step.
import { h, mount } from '../dom.js';

/**
 * `columns`: [{key, label, value(row) -> sortable, render(row) -> node|string}].
 * Returns the table element.
 */
export function sortableTable(rows, columns, { caption, rowClass, rowAttrs } = {}) {
  let sortKey = columns[0].key;
  let direction = 1;
  const tbody = h('tbody');
  const headers = columns.map((col) => {
    const arrow = h('span', { class: 'sort-arrow', 'aria-hidden': 'true' });
    const button = h('button', { type: 'button', class: 'sort' }, col.label, arrow);
    const th = h('th', { scope: 'col', 'aria-sort': 'none' }, button);
    button.addEventListener('click', () => {
      direction = sortKey === col.key ? -direction : 1;
      sortKey = col.key;
      render();
    });
    return { col, th, arrow };
  });
  function compare(a, b) {
    const col = columns.find((c) => c.key === sortKey);
    const va = col.value(a);
    const vb = col.value(b);
    if (va === vb) return 0;
    if (va === null || va === undefined) return 1; // missing values last
    if (vb === null || vb === undefined) return -1;
    return (va < vb ? -1 : 1) * direction;
  }
  function render() {
    for (const { col, th, arrow } of headers) {
      const active = col.key === sortKey;
      th.setAttribute('aria-sort', active ? (direction === 1 ? 'ascending' : 'descending') : 'none');
      arrow.textContent = active ? (direction === 1 ? ' ▲' : ' ▼') : '';
    }
    mount(tbody, [...rows].sort(compare).map((row) => h('tr',
      { class: rowClass?.(row) ?? '', ...(rowAttrs?.(row) ?? {}) },
      columns.map((col) => h('td', {}, col.render ? col.render(row) : String(col.value(row) ?? '–'))))));
  }
  render();
  return h('div', { class: 'table-scroll' }, h('table', { class: 'data sortable' },
    caption ? h('caption', {}, caption) : null,
    h('thead', {}, h('tr', {}, headers.map((x) => x.th))), tbody));
}
